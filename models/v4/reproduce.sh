#!/usr/bin/env bash
# Rebuilds models/v4 from the Bandai-Namco and CMU x HumanML3D archives (about 75 minutes of training on
# two CPU cores for the diffusion, 10 for sampling token sequences and 13 for the decoder, plus the set's
# preparation and the captions' encoding).
#   models/default/reproduce.sh [BANDAI_ARCHIVE] [CMU_ARCHIVE] [WORK_DIR]
set -euo pipefail
repo="$(cd "$(dirname "$0")/../.." && pwd)"
bandai="${1:-$repo/../shared/data/bandai-namco-motion.tar.xz}"
cmu="${2:-$repo/../shared/data/cmu-humanml3d.tar.xz}"
work="${3:-$HOME/.cache/moddm-reproduce-v4}"
moddm="$repo/build/native/cli/moddm"
/usr/bin/python3 "$repo/scripts/fetch_text_encoder.py"  # the pinned all-MiniLM-L6-v2 into models/text_encoder
mkdir -p "$work/run"
[ -d "$work/bandai-namco-motion" ] || tar xJf "$bandai" -C "$work"
[ -d "$work/cmu-humanml3d" ] || tar xJf "$cmu" -C "$work"
"$moddm" prepare "bandai=$work/bandai-namco-motion" "cmu=$work/cmu-humanml3d" "$work/data"
# v3's tokenizer (models/default), unchanged: its codes are what the diffusion learns.
cp "$repo/models/default/vqvae.json" "$repo/models/default/vqvae.pt" "$work/run/"
export OPENBLAS_NUM_THREADS=1
train=("$moddm" train diffusion --data "$work/data" --model "$work/run" --text-encoder "$repo/models/text_encoder"
       --source-weights bandai=0.65,cmu=0.35 --layers 3 --steps 50 --warmup 200 --lr 4e-4 --seed 1234 --threads 2
       --val-every 250 --checkpoint-every 250)
# Begun on a 5,000-step schedule and shortened twice to fit the time at hand: resumed at step 563 on a 4,000-step
# schedule and at step 1,030 on a 3,500-step one (each resume moves the learning rate a little down the new curve),
# and stopped at step 2,847, after validation had not improved since step 2,250 (the step kept).
"${train[@]}" --iterations 5000 --stop-after 563
"${train[@]}" --iterations 4000 --stop-after 1030 --resume
"${train[@]}" --iterations 3500 --stop-after 2847 --resume
# Guidance 2 won the validation sweep (2, 3, 4, 6; docs/RESULTS.md), with v3's decoder.
"$moddm" model export --model "$work/run" --out "$repo/models/v4" --half --guidance 2
# The repertoire with its clips' lengths (format 2; the run above wrote format 1 before lengths were recorded).
"$moddm" model repertoire --model "$repo/models/v4" --data "$work/data"
# 1,600 token sequences the diffusion generates for 400 of Bandai-Namco's training captions (10 minutes).
/usr/bin/python3 "$repo/scripts/sample_tokens.py" --model "$repo/models/v4" --data "$work/data" --source bandai \
  --out "$work/bandai_tokens.txt"
# The decoder of v3's tokenizer fine-tuned on the merged set with its encoder and codebook frozen, so that the
# tokens the diffusion learnt keep their meaning, distilling v3's own decoding of the windows v3 reconstructs within
# 40 mm and of windows of those generated sequences (docs/RESULTS.md, "Distilling v3's decoder"); 250 steps, one
# thread.
"$moddm" train vq --data "$work/data" --model "$work/decoder" --init-from "$repo/models/default" --freeze-encoder \
  --source-weights bandai=0.5,cmu=0.5 --root-path-loss 0 --global-joint-loss 0 --iterations 250 --warmup 25 \
  --lr 1e-4 --seed 1 --threads 1 --val-every 250 --checkpoint-every 250 --search 1 \
  --distill-from "$repo/models/default" --distill-weight 2 --distill-replace 0.25 --distill-max-error 40 \
  --distill-generated "$work/bandai_tokens.txt"
"$moddm" tokens export --model "$work/decoder" --out "$work/decoder-half" --half
cp "$work/decoder-half/vqvae.json" "$work/decoder-half/vqvae.pt" "$repo/models/v4/"
