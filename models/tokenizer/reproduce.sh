#!/usr/bin/env bash
# Rebuilds models/tokenizer: three fine-tunes of the shipped v3 tokenizer (models/default), about 2 hours
# 25 minutes on two CPU cores.
#   models/tokenizer/reproduce.sh [ARCHIVE] [WORK_DIR]
set -euo pipefail
repo="$(cd "$(dirname "$0")/../.." && pwd)"
archive="${1:-$repo/../shared/data/bandai-namco-motion.tar.xz}"
work="${2:-$HOME/.cache/moddm-reproduce-tokenizer}"
moddm="$repo/build/native/cli/moddm"
mkdir -p "$work"
[ -d "$work/bandai-namco-motion" ] || tar xJf "$archive" -C "$work"
"$moddm" prepare "$work/bandai-namco-motion" "$work/data"
export OPENBLAS_NUM_THREADS=1
# Validation, which picks the saved step, used nearest codes (--search 1) when these runs were made.
common=(--data "$work/data" --root-path-loss 2 --lr 1e-4 --val-every 500 --val-clips 120 --seed 1 --threads 2
  --search 1)
"$moddm" train vq "${common[@]}" --model "$work/rootpath" --init-from "$repo/models/default" \
  --global-joint-loss 0 --clip-starts 0 --iterations 3000 --warmup 200
"$moddm" train vq "${common[@]}" --model "$work/globaljoints" --init-from "$work/rootpath" \
  --global-joint-loss 4 --clip-starts 0 --iterations 3000 --warmup 200
"$moddm" train vq "${common[@]}" --model "$work/clipstarts" --init-from "$work/globaljoints" \
  --global-joint-loss 4 --clip-starts 0.25 --iterations 1500 --warmup 100
"$moddm" tokens export --model "$work/clipstarts" --out "$repo/models/tokenizer" --half --data "$work/data"
