#!/usr/bin/env bash
# Train the shipped world model from nothing with the project's own commands, then test and tune.
#
#   bash benchmarks/train_pretrained.sh            # everything; every stage resumes if rerun
#   WORK=/tmp/wp bash benchmarks/train_pretrained.sh
#
# Stages (each one is resumable: rerun the script after an interruption and it goes on):
#   1. collect 120 mixed episodes (expert, noisy expert, Brownian, passive; mixed starts)
#   2. train the ConvVAE (N_z 64)         3. train the MDRNN (512 units, sequences of 500)
#   4. the scripted model tests           5. tune RHEA and RMHC with NTBEA on the planner cases
#   6. export: half-precision checkpoints + card into pretrained/
# Training runs on CUDA when torch sees a GPU (train_*.device=auto) and says which it used.
set -euo pipefail
cd "$(dirname "$0")/.."
WP=${WP:-.venv/bin/worldplan}
WORK=${WORK:-runs/pretrained}
DATA=${DATA:-data/pretrained}
CONFIG=benchmarks/pretrained.toml
RHEA_EVALS=${RHEA_EVALS:-24}   # NTBEA evaluations (the thesis ran 100; each is 5 cases x 100 steps)
RMHC_EVALS=${RMHC_EVALS:-12}
mkdir -p "$WORK"
stamp() { date -u +%FT%TZ; }
timed() {  # timed NAME command...: run, append the wall time to $WORK/timings.tsv
  local name=$1; shift
  local start; start=$(date +%s)
  "$@"
  echo -e "$name\t$(( $(date +%s) - start ))\t$(stamp)" >> "$WORK/timings.tsv"
}

echo "[$(stamp)] torch sees: $(.venv/bin/python -c 'import torch; print("cuda " + torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu only")')"
timed collect "$WP" collect --config "$CONFIG" --out "$DATA" --no-progress
# A finished stage (its eval.json / model_test.json written) is skipped; an interrupted one resumes.
[ -f "$WORK/vae/eval.json" ] || timed train-vae "$WP" train-vae --config "$CONFIG" "$DATA" --out "$WORK/vae" \
  --no-progress
[ -f "$WORK/mdrnn/eval.json" ] || timed train-mdrnn "$WP" train-mdrnn --config "$CONFIG" "$DATA" \
  --vae "$WORK/vae/model.pt" --out "$WORK/mdrnn" --no-progress
# The model tests pass or fail on their rank-order checks; a failed check is a finding, not a stop.
[ -f "$WORK/model_test/model_test.json" ] || timed test-model "$WP" test-model --vae "$WORK/vae/model.pt" \
  --mdrnn "$WORK/mdrnn/model.pt" --out "$WORK/model_test" || true
timed tune-rhea "$WP" tune --vae "$WORK/vae/model.pt" --mdrnn "$WORK/mdrnn/model.pt" --planner rhea \
  --evals "$RHEA_EVALS" --out "$WORK/tune-rhea" --no-progress
timed tune-rmhc "$WP" tune --vae "$WORK/vae/model.pt" --mdrnn "$WORK/mdrnn/model.pt" --planner rmhc \
  --evals "$RMHC_EVALS" --out "$WORK/tune-rmhc" --no-progress
timed export .venv/bin/python benchmarks/export_pretrained.py --work "$WORK" --data "$DATA"
echo "[$(stamp)] done: src/worldplan/pretrained/ holds the model, its card and the tuned planner configs"
