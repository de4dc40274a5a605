# Sourced by run.sh and closed_loop.sh.
timed() {  # timed LABEL COMMAND...: run it, append its wall time to $OUT/wall.txt
  local label=$1 start; shift; start=$(date +%s)
  "$@"
  echo "$label: $(( $(date +%s) - start )) s" | tee -a "$OUT/wall.txt"
}
