#!/usr/bin/env bash
# Configures and builds moddm into build/ (the modules for CPython 3.11 and 3.13 land in addon/moddm/).
set -euo pipefail
cd "$(dirname "$0")/.."
cmake_args="$(scripts/python_envs.sh --cmake-args)"  # an assignment, so that set -e stops on its failure
mapfile -t python_args <<<"$cmake_args"
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DPython3_EXECUTABLE=/usr/bin/python3 "${python_args[@]}" >/dev/null
cmake --build build -j "$(nproc)"
