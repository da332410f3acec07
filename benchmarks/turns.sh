#!/usr/bin/env bash
# road8 taught the way back (issue 17): its MDRNN fine-tuned on episodes of an expert that turns
# round and drives back over its own road (benchmarks/turns.toml) beside model2's own episodes,
# its value fitted again, and the result driven on the selection tracks. Every stage resumable
# (rerun the script and it goes on where it stopped):
#
#   1. collect  RECIPE_EPISODES of model2's recipe (benchmarks/pretrained2.toml, into DATA: the first
#               episodes of its 320, the same files; rerun that recipe to complete it) and the 64
#               turn episodes of benchmarks/turns.toml (into TURNS)
#   2. mdrnn    road8's MDRNN fine-tuned on both (TUNE_EPOCHS epochs at lr 0.0005, as the refinement
#               rounds; road8's VAE, unchanged: it sees driven road as flat already)
#   3. test     the scripted model tests
#   4. value    the value head (gamma 0.99) on the frozen MDRNN, the same episodes
#   5. select   the shipped planner parameters (rhea.toml) on the SELECT random tracks 8000.. (two
#               workers), paired with road8's committed record there, and model2's
#
# Measured 2026-12-18 (docs/results.md, "Episodes that turn round"): the model tests lost slow
# driving and the grass cost, and over the first 12 selection tracks it drove -119.6 +- 88.0
# paired with road8, as often the wrong way round: pruned, not kept.
#
#   bash benchmarks/turns.sh
#   STAGES="collect mdrnn test value" bash benchmarks/turns.sh   # no driving
set -euo pipefail
cd "$(dirname "$0")/.."
WP=${WP:-.venv/bin/worldplan}
RECIPE=benchmarks/pretrained2.toml
DATA=${DATA:-data/model2}
TURNS=${TURNS:-data/turns}
RECIPE_EPISODES=${RECIPE_EPISODES:-96}
TUNE_EPOCHS=${TUNE_EPOCHS:-15}
ROAD8=benchmarks/models/road8
WORK=${WORK:-runs/turns}
STAGES=${STAGES:-collect mdrnn test value select}
SELECT=${SELECT:-20}
mkdir -p "$WORK"
source benchmarks/stages.sh   # has, timed

if has collect; then
  timed collect-recipe "$WP" collect --config "$RECIPE" --set collect.episodes="$RECIPE_EPISODES" --out "$DATA" --no-progress
  timed collect-turns "$WP" collect --config benchmarks/turns.toml --out "$TURNS" --no-progress
fi
if has mdrnn && [ ! -f "$WORK/mdrnn/eval.json" ]; then
  timed train-mdrnn "$WP" train-mdrnn --config "$RECIPE" --set train_mdrnn.epochs="$TUNE_EPOCHS" \
    --set train_mdrnn.lr=0.0005 "$DATA" "$TURNS" --vae $ROAD8/vae.pt --init $ROAD8/mdrnn.pt \
    --out "$WORK/mdrnn" --no-progress
fi
if has test && [ ! -f "$WORK/model_test/model_test.json" ]; then
  "$WP" test-model --vae $ROAD8/vae.pt --mdrnn "$WORK/mdrnn/model.pt" --out "$WORK/model_test" || true  # a finding
fi
if has value && [ ! -f "$WORK/value/eval.json" ]; then
  timed train-value "$WP" train-value "$DATA" "$TURNS" --vae $ROAD8/vae.pt --mdrnn "$WORK/mdrnn/model.pt" \
    --set value.gamma=0.99 --out "$WORK/value" --no-progress
fi
if has select; then
  timed select select_drive "$WORK/select-turns" $ROAD8/vae.pt "$WORK/value/model.pt"
  for base in benchmarks/results/road8/select-road8.json benchmarks/results/model2/select-model2.json; do
    .venv/bin/python benchmarks/paired.py "$base" "$WORK/select-turns" --save "$WORK/records"
  done
fi
