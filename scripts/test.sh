#!/usr/bin/env bash
# Installs what is missing, builds from scratch if needed, and runs every test suite
# (GoogleTest, pytest, headless Blender, a minute of each libFuzzer target) through ctest. A suite that skipped (ctest's
# "did not run": no model, fixture, build or tool) fails the run unless MODDM_ALLOW_SKIPS=1.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
scripts/build.sh
# The sentence encoder and the tokenizer reference its tests compare with; without them those tests skip.
/usr/bin/python3 scripts/fetch_text_encoder.py || [ "${MODDM_ALLOW_SKIPS:-0}" = 1 ]
log=build/ctest-summary.log
ctest --test-dir build --output-on-failure -j "$(nproc)" "$@" | tee "$log"
if grep -q "The following tests did not run" "$log"; then
  sed -n '/The following tests did not run/,/^$/p' "$log"
  if [ "${MODDM_ALLOW_SKIPS:-0}" != 1 ]; then
    echo "test.sh: the suites above did not run (see their SKIP lines); CI expects every suite to run" >&2
    exit 1
  fi
fi
