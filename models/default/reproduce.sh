#!/usr/bin/env bash
# Rebuilds models/default from the Bandai-Namco data (about 2 hours 30 minutes on two CPU cores).
#   models/default/reproduce.sh [ARCHIVE] [WORK_DIR]
set -euo pipefail
repo="$(cd "$(dirname "$0")/../.." && pwd)"
archive="${1:-$repo/../shared/data/bandai-namco-motion.tar.xz}"
work="${2:-$HOME/.cache/moddm-reproduce}"
moddm="$repo/build/native/cli/moddm"
mkdir -p "$work"
[ -d "$work/bandai-namco-motion" ] || tar xJf "$archive" -C "$work"
"$moddm" prepare "$work/bandai-namco-motion" "$work/data"
# OpenBLAS's own threads fight ATen's on two cores; the library also sets this itself.
export OPENBLAS_NUM_THREADS=1
# v3's tokenizer predates the metre losses, the clip-start windows and the token search (its validation, which
# picks the saved step, used nearest codes) that `train vq` now uses by default.
"$moddm" train vq --data "$work/data" --model "$work/run" --iterations 8000 --lr 3e-4 --warmup 300 \
  --root-path-loss 0 --global-joint-loss 0 --clip-starts 0 --search 1 --val-clips 120 --seed 1 --threads 2
"$moddm" tokens export --model "$work/run" --out "$work/ship" --half --data "$work/data"
# One thread: on two cores it ran faster (1.0 it/s) than two threads (0.7 it/s).
"$moddm" train diffusion --data "$work/data" --model "$work/ship" --iterations 3000 --seed 1234 --threads 1
# Then resumed on a 6,000-step schedule: the learning rate rises to the schedule's midpoint and decays again.
"$moddm" train diffusion --data "$work/data" --model "$work/ship" --iterations 6000 --seed 1234 --threads 1 --resume
# Guidance 2 won the `moddm eval` sweep (docs/RESULTS.md).
"$moddm" model export --model "$work/ship" --out "$repo/models/default" --half --guidance 2
