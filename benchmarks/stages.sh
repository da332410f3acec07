# Helpers of the resumable benchmark scripts; source it after setting STAGES (and WORK for timed).
#   has NAME           true when NAME is one of the words of $STAGES
#   timed NAME cmd...  run cmd, then append NAME, its wall seconds and the time to $WORK/timings.tsv
has() { [[ " ${STAGES:-} " == *" $1 "* ]]; }
timed() {
  local name=$1; shift
  local start; start=$(date +%s)
  "$@"
  echo -e "$name\t$(( $(date +%s) - start ))\t$(date -u +%FT%TZ)" >> "$WORK/timings.tsv"
}
#   select_drive OUT VAE MDRNN [ARGS...]   the shipped planner parameters (rhea.toml) on the $SELECT
#                                          selection tracks 8000.. (default 20), two workers, into OUT;
#                                          ARGS go to worldplan benchmark (e.g. --set KEY=VALUE)
select_drive() {
  local out=$1 vae=$2 mdrnn=$3; shift 3
  "${WP:-.venv/bin/worldplan}" benchmark --trials "${SELECT:-20}" --first-seed 8000 --workers 2 --planner rhea \
    --vae "$vae" --mdrnn "$mdrnn" --config src/worldplan/pretrained/rhea.toml "$@" --out "$out" --no-progress
}
