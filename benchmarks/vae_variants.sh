#!/usr/bin/env bash
# Does a VAE objective that weighs the indicator strip (the true-speed bar) or floors the KL keep
# the speed in z? Same data, same budget per variant; judged by `worldplan probe` from z alone on
# the labelled probe episodes (benchmarks/recipes/probe.toml makes them; tracks the VAEs never saw).
#
#   bash benchmarks/vae_variants.sh   # needs data/value-speed (benchmarks/model1/train_value.sh) and data/probe-*
#   EPOCHS=6 BATCHES=1500 bash benchmarks/vae_variants.sh   # model1 VAE's budget
#   VARIANTS="plain hud10" bash benchmarks/vae_variants.sh   # some of them (each run resumes)
#
# The probe's (z, h) columns use model1's MDRNN, which was trained on model1's VAE's z: only
# the z columns compare the variants.
set -euo pipefail
cd "$(dirname "$0")/.."
WP=.venv/bin/worldplan
OUT=${OUT:-runs/vae-variants}
TRAIN=${TRAIN:-data/value-speed}
EPOCHS=${EPOCHS:-2}
BATCHES=${BATCHES:-1000}
VARIANTS=${VARIANTS:-plain hud10-edge2-freebits hud10}
variant() {  # variant NAME --set ...
  local name=$1; shift
  "$WP" train-vae --config benchmarks/model1/pretrained.toml "$TRAIN" --out "$OUT/$name" --no-progress \
    --set train_vae.epochs="$EPOCHS" --set train_vae.batches_per_epoch="$BATCHES" --set train_vae.early_stop="$EPOCHS" "$@"
  "$WP" probe data/probe-mixed data/probe-agent --vae "$OUT/$name/model.pt" --mdrnn benchmarks/models/model1/mdrnn.pt \
    --out "$OUT/$name/probe" | grep -E "^\| (speed|on_grass|angle|offset) "
}
for name in $VARIANTS; do
  case $name in
    plain)                variant plain ;;
    hud10)                variant hud10 --set vae.hud_weight=10 ;;
    hud10-edge2-freebits) variant hud10-edge2-freebits --set vae.hud_weight=10 --set vae.edge_weight=2 \
                            --set vae.kl_tolerance=0.5 ;;
    *) echo "unknown variant $name" >&2; exit 2 ;;
  esac
done
