#!/usr/bin/env bash
# The GoogleTest suites built with clang under AddressSanitizer + UndefinedBehaviorSanitizer in build-asan/ (a
# separate, full build of the libraries, about 40 min at -j2 on the project's 2-core machine) and run through ctest.
# LibTorch, Eigen's BLAS and the system libraries are not instrumented; what runs in them is unchecked.
# Usage: scripts/sanitize.sh [ctest arguments]; MODDM_SANITIZE_JOBS sets the build's parallelism (default nproc).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
flags="-fsanitize=address,undefined -fno-sanitize=vptr -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g"
cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
  -DCMAKE_CXX_FLAGS="$flags" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" \
  -DCMAKE_SHARED_LINKER_FLAGS="-fsanitize=address,undefined" \
  -DMODDM_BUILD_FUZZ=OFF -DPython3_EXECUTABLE=/usr/bin/python3 >/dev/null
# Every GoogleTest binary of native/tests (one per layer).
mapfile -t suites < <(ninja -C build-asan -t targets all | sed -n 's/^\([a-z]*_tests\): phony$/\1/p')
cmake --build build-asan -j "${MODDM_SANITIZE_JOBS:-$(nproc)}" --target "${suites[@]}"
# LibTorch's own start-up allocations live until exit; leaks are not what this run looks for. No
# strict_string_checks: it makes each atoi into the WordNet text read on to the end of the file, so loading the
# lexicon (every test that encodes a caption) takes hours instead of seconds.
export ASAN_OPTIONS="detect_leaks=0:abort_on_error=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
ctest --test-dir build-asan -L native --output-on-failure -j "$(nproc)" "$@"
