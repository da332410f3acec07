#!/usr/bin/env bash
# The headline benchmarks of the shipped model (thesis 5.3, table 5.6), every run resumable:
#
#   bash benchmarks/headline.sh                 # all rows; then python benchmarks/headline_table.py
#   TRACKS=20 SMALL=5 bash benchmarks/headline.sh   # fewer tracks (say so when quoting the numbers)
#   ROWS="rhea-tuned rmhc-tuned" bash benchmarks/headline.sh   # only some rows
#
# Random tracks are seeds 0..TRACKS-1 (never used for training: model1's data are tracks
# 1000..1331, model2's 7000..7319); the simple track is seed 10. Runs land in runs/headline/<row>-<tracks>/.
# Extra arguments (e.g. --executor ray --address auto) go to every `worldplan benchmark`.
set -euo pipefail
cd "$(dirname "$0")/.."
WP=${WP:-.venv/bin/worldplan}
OUT=${OUT:-runs/headline}
TRACKS=${TRACKS:-100}      # random tracks for the RHEA and RMHC rows, tuned and preliminary (the issue: 100)
SMALL=${SMALL:-10}         # random tracks for every other row, and runs of the simple track
SWEEP=${SWEEP:-$SMALL}     # random tracks per point of the horizon sweep and the shift-buffer rows
MCTS_ITERATIONS=${MCTS_ITERATIONS:-}   # default: equal compute (population x generations simulations)
WORKERS=${WORKERS:-2}
ROWS=${ROWS:-"rhea-tuned rmhc-tuned rhea-simple rmhc-simple rhea-preliminary rmhc-preliminary thesis-best random_shooting cem mcts horizon shift repeat"}
PRELIM=benchmarks/configs
bench() {  # bench ROW TRACKS KIND [worldplan benchmark args...]
  local row=$1 trials=$2 tracks=$3; shift 3
  echo "[$(date -u +%FT%TZ)] $row: $trials $tracks tracks"
  "$WP" benchmark --trials "$trials" --tracks "$tracks" --workers "$WORKERS" --no-progress \
    --out "$OUT/$row-$tracks" "$@" "${EXTRA[@]}"
}
EXTRA=("$@")
# The shipped planner parameters, to give the baselines the same compute (model steps per decision)
# and the sweeps the same base.
read -r POP GENS HORIZON REPEAT < <(.venv/bin/python -c '
from worldplan import pretrained
from worldplan.config import load_config
p = load_config(base_file=pretrained.tuned_planner("rhea")).planner
print(p.population, p.generations, p.horizon, p.action_repeat)')
echo "tuned RHEA: population $POP, generations $GENS, horizon $HORIZON, each action held $REPEAT steps"
for row in $ROWS; do
  case $row in
    rhea-tuned)        bench rhea-tuned "$TRACKS" random --planner rhea ;;
    rmhc-tuned)        bench rmhc-tuned "$TRACKS" random --planner rmhc ;;
    rhea-simple)       bench rhea-tuned "$SMALL" simple --planner rhea ;;
    rmhc-simple)       bench rmhc-tuned "$SMALL" simple --planner rmhc ;;
    rhea-preliminary)  bench rhea-preliminary "$TRACKS" random --config "$PRELIM/preliminary-rhea.toml"
                       bench rhea-preliminary "$SMALL" simple --config "$PRELIM/preliminary-rhea.toml" ;;
    rmhc-preliminary)  bench rmhc-preliminary "$TRACKS" random --config "$PRELIM/preliminary-rmhc.toml"
                       bench rmhc-preliminary "$SMALL" simple --config "$PRELIM/preliminary-rmhc.toml" ;;
    # Equal compute: as many model steps per decision as the tuned RHEA (population x generations
    # plans of the same horizon and macro actions; MCTS: one simulation = one plan's worth of steps).
    random_shooting)   bench random_shooting "$SMALL" random --planner random_shooting \
                         --set planner.population="$POP" --set planner.generations="$GENS" \
                         --set planner.horizon="$HORIZON" --set planner.action_repeat="$REPEAT" ;;
    cem)               bench cem "$SMALL" random --planner cem --set planner.population="$POP" \
                         --set planner.generations="$GENS" --set planner.horizon="$HORIZON" \
                         --set planner.action_repeat="$REPEAT" ;;
    mcts)              bench mcts "$SMALL" random --planner mcts --set planner.horizon="$HORIZON" \
                         --set planner.action_repeat="$REPEAT" \
                         --set planner.mcts_iterations="${MCTS_ITERATIONS:-$((POP * GENS))}" ;;
    thesis-best)       bench thesis-best "$SMALL" random --config "$PRELIM/thesis-best-rhea.toml" ;;
    # The sweeps vary one parameter of the thesis's best RHEA (cheaper per step than the tuned one);
    # its own values (horizon 10, no shift buffer) are the thesis-best row.
    horizon)           for h in 5 15 20 30; do
                         bench "horizon$h" "$SWEEP" random --config "$PRELIM/thesis-best-rhea.toml" \
                           --set planner.horizon=$h
                       done ;;
    # Macro actions: the tuned RHEA with each planned action held for 1 or 3 model steps (the tuned
    # one holds each for $REPEAT, fixed while tuning by benchmarks/recipes/model1.toml).
    repeat)            for r in 1 3; do
                         bench "repeat$r" "$SWEEP" random --planner rhea --set planner.action_repeat=$r
                       done ;;
    shift)             bench shift-true "$SWEEP" random --config "$PRELIM/thesis-best-rhea.toml" \
                         --set planner.shift_buffer=true ;;
    *) echo "unknown row $row" >&2; exit 2 ;;
  esac
done
echo "[$(date -u +%FT%TZ)] done; python benchmarks/headline_table.py writes the table and plots"
