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
