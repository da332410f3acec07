#!/usr/bin/env bash
# The MDRNN variants tried against model1 (same data, same VAE), and the planner-test
# sum of each with one fixed RHEA (population 16, horizon 10, 10 generations). Needs the runs of
# benchmarks/model1/train_pretrained.sh. Measured: model1 (seq 500) 144.5, seq 64 59.2, seq 64 with
# reward weight 10 -0.2 (the expert on the same cases: 335.3).
set -euo pipefail
cd "$(dirname "$0")/.."
WP=${WP:-.venv/bin/worldplan}
VAE=runs/pretrained/vae/model.pt
train() {  # train NAME --set ...
  local name=$1; shift
  "$WP" train-mdrnn --config benchmarks/model1/pretrained.toml data/pretrained --vae "$VAE" --out "runs/variants/$name" \
    --no-progress --set train_mdrnn.epochs=40 --set train_mdrnn.early_stop=8 --set train_mdrnn.lr_patience=3 "$@"
}
train seq64 --set train_mdrnn.seq_len=64
train seq64-rw10 --set train_mdrnn.seq_len=64 --set mdrnn.reward_weight=10
for mdrnn in runs/pretrained/mdrnn runs/variants/seq64 runs/variants/seq64-rw10; do
  echo "$mdrnn:"
  "$WP" test-planner --vae "$VAE" --mdrnn "$mdrnn/model.pt" --planner rhea --set planner.population=16 \
    --set planner.generations=10 --set planner.horizon=10 | tail -1
done
