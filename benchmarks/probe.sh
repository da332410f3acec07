#!/usr/bin/env bash
# What the shipped world model knows about driving (worldplan probe), every stage resumable:
#
#   1. collect 32 labelled episodes of mixed driving (benchmarks/probe.toml, tracks 3000..3031)
#      and 8 of the tuned RHEA's own driving on model1 without the value (tracks 3100..3107: where it
#      leaves the road and stalls; the recorded probe was made before the value was shipped)
#   2. fit linear and MLP probes from z and from (z, h) to true speed, all wheels on the grass, the
#      angle to the road and the distance from the centre line; scores on held-out episodes
#
#   bash benchmarks/probe.sh                      # both stages; table in runs/probe/pretrained
#   STAGES=probe VAE=runs/vae/model.pt MDRNN=runs/mdrnn/model.pt OUT=runs/probe/mine bash benchmarks/probe.sh
set -euo pipefail
cd "$(dirname "$0")/.."
WP=.venv/bin/worldplan
DATA=${DATA:-data/probe}
STAGES=${STAGES:-collect probe}
SHIPPED=src/worldplan/pretrained
DRIVER=benchmarks/models/model1   # the agent episodes were driven by model1, shipped then
VAE=${VAE:-$SHIPPED/vae.pt}
MDRNN=${MDRNN:-$SHIPPED/mdrnn.pt}
OUT=${OUT:-runs/probe/pretrained}

source benchmarks/stages.sh   # has
if has collect; then
  "$WP" collect --config benchmarks/probe.toml --out "$DATA-mixed" --no-progress
  "$WP" collect --config $DRIVER/rhea.toml --policy agent --start mixed --episodes 8 --workers 2 --seed 3100 \
    --set collect.agent_vae=$DRIVER/vae.pt --set collect.agent_mdrnn=$DRIVER/mdrnn.pt \
    --set planner.value_weight=0 --set planner.gamma=0.95 \
    --set collect.max_steps=500 --out "$DATA-agent" --no-progress
fi
if has probe; then
  "$WP" probe "$DATA-mixed" "$DATA-agent" --vae "$VAE" --mdrnn "$MDRNN" --out "$OUT"
fi
