#!/usr/bin/env bash
# The recipe of model2 (issue 17; model1's: benchmarks/model1/), the model before the shipped road8
# (road8 learned from these episodes and one round of model2's driving: benchmarks/recipes/road_gain.toml): a world
# model trained from nothing with the project's own commands and judged by driving, every stage resumable (rerun the script and
# it goes on where it stopped):
#
#   1. collect  320 episodes of benchmarks/pretrained2.toml (tracks 7000..7319): the expert at many
#               speeds, reckless corner entries and the braking that saves them, drift-outs that
#               stall on the grass, Brownian with exclusive pedals; road, corner and grass starts
#   2. vae      the ConvVAE with the objective that keeps the speed bar in z (HUD strip x10, edges
#               x2, free bits 0.5: benchmarks/recipes/vae_variants.toml)
#   3. mdrnn    the MDRNN (512 units, sequences of 500) on its z
#   4. test     the scripted model tests
#   5. value    the value head on the frozen MDRNN (the same episodes)
#   6. probe    what its z and h know (benchmarks/recipes/probe.toml: the labelled episodes of the shipped
#               model's probe; into runs/probe/NAME/probe)
#   7. select   the proxy: the shipped planner parameters (src/worldplan/pretrained/rhea.toml, with
#               the value) on SELECT random tracks outside every benchmark (8000..), this model and
#               the shipped one side by side, one worker each, then the paired comparison
#   gas        (not among the default stages) the gas cap: the thesis capped the planner's gas at
#               0.3 because its model had never seen fast driving and its drift (thesis 5.4); this
#               model's data has both. For each cap in GAS_CAPS, this model with rhea.toml and that
#               cap on the SELECT tracks (two workers), paired with stage 7's run (cap 0.3)
#   planner    (not among the default stages) the same for each of PLANNER_SETTINGS, planner keys
#               changed each ("planner.brake_cap=0.3 planner.horizon=20"): the run select-brake_cap0.3;
#               keys joined by + change together ("planner.hold_actions=true+planner.gene_correlation=0.8":
#               select-hold_actionstrue+gene_correlation0.8)
#   8. benchmark  100 random tracks 0..99, paired with BASELINE, the shipped model's committed record;
#               the records go to $WORK/records; the run resumes where it stopped (runs/ does
#               not travel between sessions: keep a partial run's compact record, marked partial)
#   9. ship     benchmarks/ship_model.py: this model becomes the shipped one if stage 8 measured it
#               at least 2 standard errors above BASELINE over 100 tracks (else it says why not);
#               the model before goes to RETIRE, and CARD (what the stages measured, written from
#               their records: benchmarks/results/model2/card.md is model2's) becomes its CARD.md
#
#   bash benchmarks/train_pretrained.sh           # stages 1-8 into runs/model3; ship is never implied
#   STAGES="select benchmark" bash benchmarks/train_pretrained.sh
#   STAGES=ship bash benchmarks/train_pretrained.sh   # ship it if it drove better, named model3
#   # model2's weights on the 100 tracks, paired with model1,
#   # the pairing they were shipped on:
#   WORK=runs/model2 VAE=benchmarks/models/model2/vae.pt MDRNN=benchmarks/models/model2/mdrnn.pt \
#     BASELINE=benchmarks/results/value/rhea-value0.1-seed0.json STAGES=benchmark bash benchmarks/train_pretrained.sh
# (stage 8's run is named by WORK; a BASELINE record of the same name is refused before driving,
# since their records would be one file.)
# Training runs on CUDA when torch sees a GPU (train_*.device=auto).
set -euo pipefail
cd "$(dirname "$0")/.."
WP=${WP:-.venv/bin/worldplan}
CONFIG=benchmarks/pretrained2.toml
DATA=${DATA:-data/model2}
WORK=${WORK:-runs/model3}   # a new model (model2 was trained in runs/model2; model1 in runs/pretrained)
STAGES=${STAGES:-collect vae mdrnn test value probe select benchmark}
SELECT=${SELECT:-20}
GAS_CAPS=${GAS_CAPS:-0.5 1.0}
PLANNER_SETTINGS=${PLANNER_SETTINGS:-planner.brake_cap=0.3}
SHIPPED=src/worldplan/pretrained
BASELINE=${BASELINE:-benchmarks/results/model2/model2-rhea-seed0.json}   # the shipped model (model2), tracks 0..99
RETIRE=${RETIRE:-benchmarks/models/model2}   # where the shipped model is kept (its folder keeps it already)
RUN="$WORK/$(basename "$WORK")-rhea-seed0"   # stage 8, named by WORK (runs/model2: model2-rhea-seed0)
NAME=${NAME:-$(basename "$WORK")}   # the model's name in the shipped card.json (model3, ...)
CARD=${CARD:-benchmarks/results/$NAME/card.md}   # what its training and tests measured (write it first)
mkdir -p "$WORK"
source benchmarks/stages.sh   # has, timed
if has benchmark && [ "$(basename "$BASELINE" .json)" = "$(basename "$RUN")" ]; then
  echo "BASELINE $BASELINE has the name of this run ($RUN): their records would be one file;" \
       "give a new model another WORK (runs/model3), or pair model2 with the model before it:" \
       "BASELINE=benchmarks/results/value/rhea-value0.1-seed0.json" >&2
  exit 2
fi
VAE=${VAE:-$WORK/vae/model.pt}
MDRNN=${MDRNN:-$WORK/value/model.pt}   # the MDRNN with its value head

has collect && timed collect "$WP" collect --config "$CONFIG" --out "$DATA" --no-progress
if has vae && [ ! -f "$WORK/vae/eval.json" ]; then
  timed train-vae "$WP" train-vae --config "$CONFIG" "$DATA" --out "$WORK/vae" --no-progress
fi
if has mdrnn && [ ! -f "$WORK/mdrnn/eval.json" ]; then
  timed train-mdrnn "$WP" train-mdrnn --config "$CONFIG" "$DATA" --vae "$WORK/vae/model.pt" --out "$WORK/mdrnn" \
    --no-progress
fi
if has test && [ ! -f "$WORK/model_test/model_test.json" ]; then
  # a failed rank order is a finding, not a stop
  timed test-model "$WP" test-model --vae "$WORK/vae/model.pt" --mdrnn "$WORK/mdrnn/model.pt" --out "$WORK/model_test" || true
fi
if has value && [ ! -f "$WORK/value/eval.json" ]; then
  timed train-value "$WP" train-value "$DATA" --vae "$WORK/vae/model.pt" --mdrnn "$WORK/mdrnn/model.pt" \
    --set value.gamma=0.99 --out "$WORK/value" --no-progress
fi
if has probe; then
  "$WP" recipe benchmarks/recipes/probe.toml --var NAME="$NAME" --var VAE="$VAE" --var MDRNN="$MDRNN"
fi
if has select; then
  # both models at once, one worker each, so that a run cut short still has paired tracks
  "$WP" benchmark --trials "$SELECT" --first-seed 8000 --workers 1 --planner rhea --vae "$VAE" --mdrnn "$MDRNN" \
    --config $SHIPPED/rhea.toml --out "$WORK/select-model2" --no-progress > "$WORK/select-model2.log" 2>&1 &
  "$WP" benchmark --trials "$SELECT" --first-seed 8000 --workers 1 --planner rhea \
    --config $SHIPPED/rhea.toml --out "$WORK/select-shipped" --no-progress > "$WORK/select-shipped.log" 2>&1 &
  wait
  .venv/bin/python benchmarks/paired.py "$WORK/select-shipped" "$WORK/select-model2"
fi
select_with() {  # select_with NAME KEY=VALUE[+KEY=VALUE...]: stage 7's drive with planner settings changed, paired with it
  local base="$WORK/select-model2"   # stage 7's run, or model2's committed record
  [ -d "$base" ] || base=benchmarks/results/model2/select-model2.json
  local sets=() keys=() one
  IFS=+ read -ra keys <<< "$2"
  for one in "${keys[@]}"; do sets+=(--set "$one"); done
  timed "$1" select_drive "$WORK/select-$1" "$VAE" "$MDRNN" "${sets[@]}"
  .venv/bin/python benchmarks/paired.py "$base" "$WORK/select-$1" --save "$WORK/records"
}
if has gas; then
  for cap in $GAS_CAPS; do select_with "gas$cap" planner.gas_cap="$cap"; done
fi
if has planner; then
  for setting in $PLANNER_SETTINGS; do   # planner.brake_cap=0.3 -> select-brake_cap0.3
    name=$(sed -E 's/planner\.//g; s/=//g' <<< "$setting")   # planner.b=1+planner.c=2 -> select-b1+c2
    select_with "$name" "$setting"
  done
fi
if has benchmark; then
  timed benchmark "$WP" benchmark --trials 100 --first-seed 0 --workers 2 --planner rhea --vae "$VAE" \
    --mdrnn "$MDRNN" --config $SHIPPED/rhea.toml --out "$RUN" --no-progress
  .venv/bin/python benchmarks/paired.py "$BASELINE" "$RUN" --save "$WORK/records"
fi
if has ship; then
  .venv/bin/python benchmarks/ship_model.py --vae "$VAE" --mdrnn "$MDRNN" \
    --evidence "$WORK/records/$(basename "$BASELINE" .json)-vs-$(basename "$RUN").json" \
    --card "$CARD" --name "$NAME" --retire "$RETIRE"
fi
