#!/bin/sh
# tools/scripts/sweep_fit.sh — the fitting-constant sweep of docs/RESULTS.md ("Choosing the
# fitting settings"), rerunnable with new weights. Never run it on the reported benchmark.
#
#   tools/scripts/sweep_fit.sh CONFIGS [OUT]
#
# CONFIGS: one configuration a line, "name|iterations|seeds|phd_eval arguments" (seeds
# space-separated; '#' lines are comments), e.g.
#   base|100 300|1 2 3|
#   authors-lp|100 300|1|--fit-set lambda_p=1
# Each (configuration, iterations, seed) runs
#   ./phd_eval --bench $BENCH --methods $METHODS --iterations N --seed S ARGS --out OUT/name-itN-sS
# with OMP_NUM_THREADS=1 under nice, $JOBS at a time (default 2), and appends a line to
# OUT/summary.tsv: name, iterations, seed, then per method MPJPE, PA-MPJPE, C-MPJPE (mm),
# s/frame, accel and accel_cam (mm/frame^2; the sequence stage's settings: --seq-set).
# Defaults: BENCH=out/tune-s2 (made by ./phd_data benchmark --split val --subjects 8
# --frames 30 --seed 2 --out out/tune-s2), METHODS=phd,phd-no-angle.
set -eu
CONFIGS=$1
OUT=${2:-out/sweep}
BENCH=${BENCH:-out/tune-s2}
METHODS=${METHODS:-phd,phd-no-angle}
JOBS=${JOBS:-2}
mkdir -p "$OUT"
one() {  # name iterations seed args...
  name=$1 it=$2 seed=$3
  shift 3
  dir="$OUT/$name-it$it-s$seed"
  if [ ! -f "$dir/report.md" ]; then
    # shellcheck disable=SC2068
    OMP_NUM_THREADS=1 nice -n 10 ./phd_eval --bench "$BENCH" --methods "$METHODS" --iterations "$it" --seed "$seed" $@ --out "$dir" \
      >"$dir.log" 2>&1 || { echo "$name it $it seed $seed: failed (see $dir.log)" >&2; return 0; }
  fi
  line=$(printf '%s\t%s\t%s' "$name" "$it" "$seed")
  for m in $(echo "$METHODS" | tr ',' ' '); do
    t1=$(awk -F'|' -v m=" $m " '/^## Table 1/{t=1} /^## Table 2/{t=0} t && $2==m {gsub(/ /,""); print $3 "\t" $4 "\t" $10 "\t" $8 "\t" $9; exit}' "$dir/report.md")
    t2=$(awk -F'|' -v m=" $m " '/^## Table 2/{t=1} /^## Table 3/{t=0} t && $2==m {gsub(/ /,""); print $3; exit}' "$dir/report.md")
    line=$(printf '%s\t%s\t%s' "$line" "$m" "$(echo "$t1" | cut -f1,2)	$t2	$(echo "$t1" | cut -f3-5)")
  done
  printf '%s\n' "$line" >>"$OUT/summary.tsv"
}
# One job a line, $JOBS at a time (the script calls itself for each).
if [ "${SWEEP_ONE:-}" = 1 ]; then
  one "$3" "$4" "$5" $6
  exit 0
fi
grep -v '^#' "$CONFIGS" | grep -v '^$' | while IFS='|' read -r name its seeds args; do
  for it in $its; do
    for seed in $seeds; do
      printf '%s\n%s\n%s\n%s\n' "$name" "$it" "$seed" "$args"
    done
  done
done | tr '\n' '\0' | SWEEP_ONE=1 xargs -0 -n 4 -P "$JOBS" "$0" "$CONFIGS" "$OUT"
