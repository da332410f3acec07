#!/usr/bin/env bash
# The value head of model1 (the world model shipped until model2 replaced it), and the evidence
# that planning with it drives better
# (every stage resumable: rerun the script and it goes on where it stopped).
#
#   1. collect 60 episodes driven at many speeds (model1's second dataset's settings,
#      benchmarks/model1/pretrained-speed.toml) on new tracks 2000..2059
#   2. collect 16 episodes of the tuned RHEA's own driving (tracks 2100..2115), where it goes off
#      the road and stands still on the grass: the states a value must judge
#   3. fit the value head of model1's MDRNN (frozen) to their returns: worldplan train-value
#   4. the tuned RHEA with and without the value on the same TRACKS random tracks, both at once
#      (one worker each), then the paired comparison (benchmarks/paired.py)
#   5. sweep: the tuned RHEA with the value at other horizons (HORIZONS, genes of ACTION_REPEAT
#      frames each; the tuned one is 15) on the same tracks, two workers, paired with stage 4's run
#
#   bash benchmarks/model1/train_value.sh                   # all stages
#   STAGES="collect train" bash benchmarks/model1/train_value.sh
#   TRACKS=20 FIRST_SEED=5000 STAGES=benchmark bash benchmarks/model1/train_value.sh   # tracks outside 0..99
#   STAGES=sweep HORIZONS="10 20 5" bash benchmarks/model1/train_value.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
WP=.venv/bin/worldplan
DATA=${DATA:-data/value}
RUNS=${RUNS:-runs/value}
STAGES=${STAGES:-collect train benchmark sweep}
HORIZONS=${HORIZONS:-10 20 5}
TRACKS=${TRACKS:-100}
FIRST_SEED=${FIRST_SEED:-0}
WEIGHT=${WEIGHT:-0.1}   # chosen on tracks 5000-5003 (docs/results.md)
GAMMA=${GAMMA:-0.99}
MODEL=benchmarks/models/model1   # shipped until model2 replaced it
mkdir -p "$RUNS"

source benchmarks/stages.sh   # has
if has collect; then
  "$WP" collect --config benchmarks/model1/pretrained-speed.toml --episodes 60 --seed 2000 --out "$DATA-speed" --no-progress
  # the tuned RHEA as it was before the value was shipped (its own driving is what the value judges)
  "$WP" collect --config $MODEL/rhea.toml --policy agent --start mixed --episodes 16 --workers 2 --seed 2100 \
    --set collect.agent_vae=$MODEL/vae.pt --set collect.agent_mdrnn=$MODEL/mdrnn.pt \
    --set planner.value_weight=0 --set planner.gamma=0.95 \
    --set collect.max_steps=1000 --out "$DATA-agent" --no-progress
fi
if has train; then
  "$WP" train-value "$DATA-speed" "$DATA-agent" --vae $MODEL/vae.pt --mdrnn $MODEL/mdrnn.pt \
    --set value.gamma="$GAMMA" --out "$RUNS/train" --no-progress
fi
if has benchmark; then
  # both conditions at once, one worker each, so that a run cut short still has paired tracks
  for weight in 0 "$WEIGHT"; do
    "$WP" benchmark --trials "$TRACKS" --first-seed "$FIRST_SEED" --workers 1 --planner rhea \
      --vae $MODEL/vae.pt --mdrnn "$RUNS/train/model.pt" --config $MODEL/rhea.toml \
      --set planner.value_weight="$weight" --set planner.gamma="$GAMMA" \
      --out "$RUNS/rhea-value$weight-seed$FIRST_SEED" --no-progress > "$RUNS/rhea-value$weight-seed$FIRST_SEED.log" 2>&1 &
  done
  wait
  .venv/bin/python benchmarks/paired.py "$RUNS/rhea-value0-seed$FIRST_SEED" "$RUNS/rhea-value$WEIGHT-seed$FIRST_SEED"
fi
if has sweep; then
  for horizon in $HORIZONS; do
    run="$RUNS/rhea-value$WEIGHT-h$horizon-seed$FIRST_SEED"
    "$WP" benchmark --trials "$TRACKS" --first-seed "$FIRST_SEED" --workers 2 --planner rhea \
      --vae $MODEL/vae.pt --mdrnn "$RUNS/train/model.pt" --config $MODEL/rhea.toml \
      --set planner.value_weight="$WEIGHT" --set planner.gamma="$GAMMA" --set planner.horizon="$horizon" \
      --out "$run" --no-progress > "$run.log" 2>&1
    .venv/bin/python benchmarks/paired.py "$RUNS/rhea-value$WEIGHT-seed$FIRST_SEED" "$run"
  done
fi
