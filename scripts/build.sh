#!/usr/bin/env bash
# Configures and builds moddm into build/ (the modules for CPython 3.11 and 3.13 land in addon/moddm/). With target
# names as arguments it builds only those and takes only pybind11 from PyPI (scripts/setup.sh: the command-line
# tool and the module); with none, everything the tests need, the Blender matrix's venvs included.
set -euo pipefail
cd "$(dirname "$0")/.."
targets=()
for t in "$@"; do targets+=(--target "$t"); done
if [ $# -gt 0 ]; then envs=(--cmake-args --pybind11-only); else envs=(--cmake-args); fi
cmake_args="$(scripts/python_envs.sh "${envs[@]}")"  # an assignment, so that set -e stops on its failure
mapfile -t python_args <<<"$cmake_args"
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DPython3_EXECUTABLE=/usr/bin/python3 "${python_args[@]}" >/dev/null
cmake --build build -j "$(nproc)" "${targets[@]}"
