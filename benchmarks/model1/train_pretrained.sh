#!/usr/bin/env bash
# Train model1, the world model shipped until model2 (benchmarks/train_pretrained.sh) replaced it,
# from nothing with the project's own commands, then test and tune; it writes benchmarks/models/model1.
#
#   bash benchmarks/model1/train_pretrained.sh            # everything; every stage resumes if rerun
#   WORK=/tmp/wp bash benchmarks/model1/train_pretrained.sh
#
# Stages (each one is resumable: rerun the script after an interruption and it goes on):
#   1. collect 120 mixed episodes (expert, noisy expert, Brownian, passive; mixed starts)
#   2. train the ConvVAE (N_z 64)         3. train the MDRNN (512 units, sequences of 500)
#   4. collect 168 episodes driven at many speeds (benchmarks/model1/pretrained-speed.toml) and fine-tune
#      the MDRNN on both datasets (the VAE is kept: the frames are of the same kind)
#   5. the scripted model tests           6. tune RHEA and RMHC with NTBEA on the planner cases
#   7. export: half-precision checkpoints + card into benchmarks/models/model1/
#   8. a round of the planner's own driving (the iterative trainer's idea, thesis 7.1): the tuned
#      RHEA on that model drives 32 episodes, and the MDRNN is fine-tuned on all three datasets
#   9. the model tests of the final MDRNN, and export it (the planner parameters of stage 6 are kept)
#  10. the value head: bash benchmarks/model1/train_value.sh, then python benchmarks/model1/ship_value.py (docs/results.md)
# Training runs on CUDA when torch sees a GPU (train_*.device=auto) and says which it used.
set -euo pipefail
cd "$(dirname "$0")/../.."
WP=${WP:-.venv/bin/worldplan}
WORK=${WORK:-runs/pretrained}
DATA=${DATA:-data/pretrained}
CONFIG=benchmarks/model1/pretrained.toml
RHEA_EVALS=${RHEA_EVALS:-24}   # NTBEA evaluations (the thesis ran 100; each is 5 cases x 100 steps)
RMHC_EVALS=${RMHC_EVALS:-12}
REPEAT=${REPEAT:-2}            # planner.action_repeat held fixed while tuning (benchmarks/headline.sh: the sweep)
mkdir -p "$WORK"
stamp() { date -u +%FT%TZ; }
source benchmarks/stages.sh   # timed

echo "[$(stamp)] torch sees: $(.venv/bin/python -c 'import torch; print("cuda " + torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu only")')"
timed collect "$WP" collect --config "$CONFIG" --out "$DATA" --no-progress
# A finished stage (its eval.json / model_test.json written) is skipped; an interrupted one resumes.
[ -f "$WORK/vae/eval.json" ] || timed train-vae "$WP" train-vae --config "$CONFIG" "$DATA" --out "$WORK/vae" \
  --no-progress
[ -f "$WORK/mdrnn/eval.json" ] || timed train-mdrnn "$WP" train-mdrnn --config "$CONFIG" "$DATA" \
  --vae "$WORK/vae/model.pt" --out "$WORK/mdrnn" --no-progress
timed collect-speeds "$WP" collect --config benchmarks/model1/pretrained-speed.toml --out "$DATA-speed" --no-progress
FINE_TUNE=(--set train_mdrnn.epochs=40 --set train_mdrnn.lr=0.0005 --set train_mdrnn.lr_patience=6
           --set train_mdrnn.early_stop=20)
[ -f "$WORK/mdrnn-speed/eval.json" ] || timed fine-tune-mdrnn "$WP" train-mdrnn --config "$CONFIG" "$DATA" \
  "$DATA-speed" --vae "$WORK/vae/model.pt" --init "$WORK/mdrnn/model.pt" --out "$WORK/mdrnn-speed" \
  "${FINE_TUNE[@]}" --no-progress
MDRNN="$WORK/mdrnn-speed/model.pt"
# The model tests pass or fail on their rank-order checks; a failed check is a finding, not a stop.
[ -f "$WORK/model_test/model_test.json" ] || timed test-model "$WP" test-model --vae "$WORK/vae/model.pt" \
  --mdrnn "$MDRNN" --out "$WORK/model_test" || true
timed tune-rhea "$WP" tune --vae "$WORK/vae/model.pt" --mdrnn "$MDRNN" --planner rhea \
  --set planner.action_repeat="$REPEAT" --evals "$RHEA_EVALS" --out "$WORK/tune-rhea" --no-progress
timed tune-rmhc "$WP" tune --vae "$WORK/vae/model.pt" --mdrnn "$MDRNN" --planner rmhc \
  --set planner.action_repeat="$REPEAT" --evals "$RMHC_EVALS" --out "$WORK/tune-rmhc" --no-progress
timed export .venv/bin/python benchmarks/model1/export_pretrained.py --work "$WORK" --mdrnn-run mdrnn-speed \
  --data "$DATA" "$DATA-speed"

# The planner's own episodes: where it really goes (into corners too fast, off the road, stalled on
# the grass), which the expert and Brownian data hardly show. The tuned RHEA on the model exported
# above (with the collector's exploration noise, collect.agent_noise) drives 32 episodes from mixed
# starts on new tracks; the MDRNN is fine-tuned from mdrnn-speed on all three datasets and exported.
# (A second such round, the same commands with the new model driving, scored lower: README.)
timed collect-agent1 "$WP" collect --config benchmarks/models/model1/rhea.toml --policy agent --start mixed \
  --episodes 32 --workers 2 --seed 1300 --set collect.agent_vae=benchmarks/models/model1/vae.pt \
  --set collect.agent_mdrnn=benchmarks/models/model1/mdrnn.pt --set collect.max_steps=1000 --out "$DATA-agent1" \
  --set planner.value_weight=0 --set planner.gamma=0.95 --no-progress
[ -f "$WORK/mdrnn-agent1/eval.json" ] || timed fine-tune-agent1 "$WP" train-mdrnn --config "$CONFIG" "$DATA" \
  "$DATA-speed" "$DATA-agent1" --vae "$WORK/vae/model.pt" --init "$WORK/mdrnn-speed/model.pt" \
  --out "$WORK/mdrnn-agent1" "${FINE_TUNE[@]}" --no-progress
[ -f "$WORK/model_test-agent1/model_test.json" ] || timed test-model-agent1 "$WP" test-model \
  --vae "$WORK/vae/model.pt" --mdrnn "$WORK/mdrnn-agent1/model.pt" --out "$WORK/model_test-agent1" || true
timed export-agent1 .venv/bin/python benchmarks/model1/export_pretrained.py --work "$WORK" --mdrnn-run mdrnn-agent1 \
  --model-test model_test-agent1 --tuned-with mdrnn-speed --data "$DATA" "$DATA-speed" "$DATA-agent1"
echo "[$(stamp)] done: benchmarks/models/model1/ holds the model, its card and the tuned planner configs;"
echo "  its value head: bash benchmarks/model1/train_value.sh, then python benchmarks/model1/ship_value.py (docs/results.md)"
