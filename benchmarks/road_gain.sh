#!/usr/bin/env bash
# The road already driven, made visible (issue 17, item 3): the game draws each new tile in one of
# three grays (100, 102, 105 of 255 in a 64x64 frame) and paints it the flat 100 once the car has
# touched it. Model2's VAE reconstructs the road as one smooth gray, so its planner cannot tell
# road that pays from road it has driven: model2-round1 drove 175 of its 950 steps a track the
# wrong way round on the 20 selection tracks. This trains a world model whose VAE sees the road's
# shading stretched GAIN times (vae.road_gain), on the same episodes model2-round1 learned from
# (model2's 320 and round 1's 32 of the planner's own), and drives it; every stage resumable
# (rerun the script and it goes on where it stopped):
#
#   1. vae      the ConvVAE of benchmarks/pretrained2.toml (HUD x10, edges x2, free bits 0.5), road_gain
#               GAIN, VAE_EPOCHS epochs of 48,000 images (model2's: 6; 4 fit one 3-hour session on a
#               2-core CPU with the rest, and one epoch already shows the new road lighter than the driven)
#   2. mdrnn    the MDRNN of benchmarks/pretrained2.toml (512 units, sequences of 500) on its z
#   3. test     the scripted model tests
#   4. value    the value head (gamma 0.99) on the frozen MDRNN, the same episodes
#   5. select   the shipped planner parameters (rhea.toml) on the SELECT random tracks 8000.. (two
#               workers), paired with model2-round1's committed record (the same episodes, the raw
#               VAE; float32 on the AMD EPYC) and model2's
#
#   bash benchmarks/road_gain.sh
#   STAGES="vae mdrnn test value" bash benchmarks/road_gain.sh   # no driving
# DATA: model2's episodes (`STAGES=collect bash benchmarks/train_pretrained.sh`); ROUND1: round 1
# of model2's refinement (`worldplan iterate --config benchmarks/refine_model2.toml ...`, the
# command in benchmarks/refine_model2.toml; round 1 is its first 32 episodes).
set -euo pipefail
cd "$(dirname "$0")/.."
WP=${WP:-.venv/bin/worldplan}
CONFIG=benchmarks/pretrained2.toml
DATA=${DATA:-data/model2}
ROUND1=${ROUND1:-runs/refine-model2/data/round_01}
GAIN=${GAIN:-8}
VAE_EPOCHS=${VAE_EPOCHS:-4}
WORK=${WORK:-runs/road_gain$GAIN}
STAGES=${STAGES:-vae mdrnn test value select}
SELECT=${SELECT:-20}
for dir in "$DATA" "$ROUND1"; do
  [ -d "$dir" ] || { echo "dataset $dir is missing: see the head of $0 for the commands that make it" >&2; exit 2; }
done
mkdir -p "$WORK"
source benchmarks/stages.sh   # has, timed

if has vae && [ ! -f "$WORK/vae/eval.json" ]; then
  timed train-vae "$WP" train-vae --config "$CONFIG" --set vae.road_gain="$GAIN" --set train_vae.epochs="$VAE_EPOCHS" \
    "$DATA" "$ROUND1" --out "$WORK/vae" --no-progress
fi
if has mdrnn && [ ! -f "$WORK/mdrnn/eval.json" ]; then
  timed train-mdrnn "$WP" train-mdrnn --config "$CONFIG" "$DATA" "$ROUND1" --vae "$WORK/vae/model.pt" \
    --out "$WORK/mdrnn" --no-progress
fi
if has test && [ ! -f "$WORK/model_test/model_test.json" ]; then
  "$WP" test-model --vae "$WORK/vae/model.pt" --mdrnn "$WORK/mdrnn/model.pt" --out "$WORK/model_test" || true  # a finding
fi
if has value && [ ! -f "$WORK/value/eval.json" ]; then
  timed train-value "$WP" train-value "$DATA" "$ROUND1" --vae "$WORK/vae/model.pt" --mdrnn "$WORK/mdrnn/model.pt" \
    --set value.gamma=0.99 --out "$WORK/value" --no-progress
fi
if has select; then
  timed select select_drive "$WORK/select-road$GAIN" "$WORK/vae/model.pt" "$WORK/value/model.pt"
  for base in benchmarks/results/model2/select-model2-round1.json benchmarks/results/model2/select-model2.json; do
    .venv/bin/python benchmarks/paired.py "$base" "$WORK/select-road$GAIN" --save "$WORK/records"
  done
fi
