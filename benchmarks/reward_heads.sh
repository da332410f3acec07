#!/usr/bin/env bash
# The reward head options of issue 17 on model2's data and VAE, judged by the model tests' costs
# and by driving; every stage resumable (rerun the script and it goes on where it stopped):
#
#   1. collect  model2's data (benchmarks/train_pretrained.sh's collect stage: the same 320 episodes)
#   2. mdrnn    for each VARIANT, an MDRNN trained as model2's was (benchmarks/pretrained2.toml)
#               with model2's committed VAE, but another reward head:
#                 tile    mdrnn.reward_head = tile_event (the tile event by cross-entropy)
#                 clip3   mdrnn.reward_clip = 3 (the MSE head on targets clipped at +3, the thesis code)
#                 rw5     mdrnn.reward_weight = 5 (the MSE head, five times the weight in the loss)
#   3. test     its model tests: the 8 rank orders and the costs (standing still and the grass
#               at most 0 and below slow driving on the road)
#   4. value    its value head (gamma 0.99), as model2's
#   5. select   the shipped planner parameters (rhea.toml) on the SELECT random tracks 8000.. (two
#               workers), paired with model2 on the same tracks: its committed float32 record where
#               this CPU plans in float32, else model2 driven here first (stage base)
#
#   bash benchmarks/reward_heads.sh                        # every variant, every stage
#   VARIANTS=tile STAGES="collect mdrnn test" bash benchmarks/reward_heads.sh   # no driving
set -euo pipefail
cd "$(dirname "$0")/.."
WP=${WP:-.venv/bin/worldplan}
CONFIG=benchmarks/pretrained2.toml
DATA=${DATA:-data/model2}
WORK=${WORK:-runs/reward_heads}
VARIANTS=${VARIANTS:-tile clip3 rw5}
STAGES=${STAGES:-collect mdrnn test value select}
SELECT=${SELECT:-20}
MODEL2=benchmarks/models/model2
VAE=$MODEL2/vae.pt
mkdir -p "$WORK"
source benchmarks/stages.sh   # has, timed

setting() {
  case $1 in
    tile) echo "--set mdrnn.reward_head=tile_event" ;;
    clip3) echo "--set mdrnn.reward_clip=3" ;;
    rw5) echo "--set mdrnn.reward_weight=5" ;;
    *) echo "unknown variant $1 (tile, clip3, rw5)" >&2; exit 2 ;;
  esac
}
for v in $VARIANTS; do setting "$v" > /dev/null; done   # a typo stops here, before hours of work

has collect && DATA="$DATA" STAGES=collect bash benchmarks/train_pretrained.sh
here=$(.venv/bin/python -c 'from worldplan.planning.precision import resolve; print(resolve("auto"))')
base=benchmarks/results/model2/select-model2.json   # float32 on the AMD EPYC, 2026-12-16
if has select && [ "$here" != float32 ]; then
  base="$WORK/select-model2"
  select_drive "$base" "$VAE" $MODEL2/mdrnn.pt
fi
for v in $VARIANTS; do
  run="$WORK/$v"
  read -ra head <<< "$(setting "$v")"
  if has mdrnn && [ ! -f "$run/mdrnn/eval.json" ]; then
    timed "mdrnn-$v" "$WP" train-mdrnn --config "$CONFIG" "${head[@]}" "$DATA" --vae "$VAE" --out "$run/mdrnn" \
      --no-progress
  fi
  if has test && [ ! -f "$run/model_test/model_test.json" ]; then
    "$WP" test-model --vae "$VAE" --mdrnn "$run/mdrnn/model.pt" --out "$run/model_test" || true  # a finding
  fi
  if has value && [ ! -f "$run/value/eval.json" ]; then
    timed "value-$v" "$WP" train-value "$DATA" --vae "$VAE" --mdrnn "$run/mdrnn/model.pt" --set value.gamma=0.99 \
      --out "$run/value" --no-progress
  fi
  if has select; then
    timed "select-$v" select_drive "$WORK/select-$v" "$VAE" "$run/value/model.pt"
    .venv/bin/python benchmarks/paired.py "$base" "$WORK/select-$v" --save "$WORK/records"
  fi
done
