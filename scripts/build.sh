#!/usr/bin/env bash
# Configures and builds moddm into build/ (the module lands in addon/moddm/). With target names as arguments it
# builds only those (scripts/setup.sh: the command-line tool and the module); with none, everything the tests need.
set -euo pipefail
cd "$(dirname "$0")/.."
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DPython3_EXECUTABLE=/usr/bin/python3 >/dev/null
targets=()
for t in "$@"; do targets+=(--target "$t"); done
cmake --build build -j "$(nproc)" "${targets[@]}"
