#!/usr/bin/env bash
# tests/mpi/run.sh — phd_train over MPI gives the weights of one process, bit for bit.
# Needs OpenMPI (apt-get install libopenmpi-dev openmpi-bin) and builds `make MPI=1`
# (build/release-mpi/phd_train) if it is not there. A tiny configuration (width 32, one
# block, batch 8 in 4 micro-batches, 40 steps, checkpoints and validation every 20):
#   1. mpirun -np 2 writes the same weights and checkpoint bytes as -np 1;
#   2. -np 3 (micro-batches 0 | 1 | 2,3: uneven shares) the same;
#   3. the 2-rank run stopped at its step-20 checkpoint and resumed with 1 rank ends the same;
#   4. the default (non-MPI) ./phd_train, with 2 OpenMP threads, the same;
#   5. and, so that the comparisons are not vacuous, --micro-batches 2 gives other weights.
# Prints one line per check and last "mpi: N passed, N failed"; exit status 1 if any failed.
set -uo pipefail
cd "$(dirname "$0")/../.."
if ! command -v mpirun > /dev/null || ! command -v mpicxx > /dev/null; then
  echo "mpi: SKIPPED: no mpirun / mpicxx (apt-get install libopenmpi-dev openmpi-bin)"
  echo "mpi: 0 passed, 0 failed"
  exit 0
fi
BIN=build/release-mpi/phd_train
make MPI=1 "$BIN" > build/mpi-build.log 2>&1 || {
  echo "mpi: FAILED: make MPI=1 (build/mpi-build.log)"
  echo "mpi: 0 passed, 1 failed"
  exit 1
}
if [ "$(id -u)" = 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
export OMP_NUM_THREADS=1
D=build/mpi-test
rm -rf "$D" && mkdir -p "$D"
ARGS=(--width 32 --depth 1 --heads 2 --mlp-ratio 2 --batch 8 --micro-batches 4 --warmup 5 --stage1-steps 10
  --val-every 20 --val-frames 4 --checkpoint-every 20)
passed=0
failed=0
# train NAME NP STEPS [extra...]: one run into $D/NAME.{safetensors,ckpt}, its log in $D/NAME.log.
train() {
  local name=$1 np=$2 steps=$3
  shift 3
  mpirun --oversubscribe -np "$np" "$BIN" "${ARGS[@]}" --steps "$steps" --out "$D/$name.safetensors" --checkpoint "$D/$name.ckpt" "$@" \
    >> "$D/$name.log" 2>&1
}
# same LABEL NAME: NAME's weights and checkpoint are byte for byte those of the 1-rank run.
same() {
  if cmp -s "$D/np1.safetensors" "$D/$2.safetensors" && cmp -s "$D/np1.ckpt" "$D/$2.ckpt"; then
    echo "mpi: PASSED: $1"
    passed=$((passed + 1))
  else
    echo "mpi: FAILED: $1 (weights or checkpoint differ; logs in $D)"
    failed=$((failed + 1))
  fi
}
if ! train np1 1 40; then
  echo "mpi: FAILED: the 1-rank run ($D/np1.log)"
  echo "mpi: 0 passed, 1 failed"
  exit 1
fi
# run_same LABEL NAME NP: a 40-step run on NP ranks, then same.
run_same() {
  if train "$2" "$3" 40; then
    same "$1" "$2"
  else
    echo "mpi: FAILED: $1: the run failed ($D/$2.log)"
    failed=$((failed + 1))
  fi
}
run_same "-np 2 = -np 1 after 40 steps (weights + checkpoint)" np2 2
run_same "-np 3 (uneven shares: micro-batches 0 | 1 | 2,3) = -np 1" np3 3
if train resumed 2 20 && train resumed 1 40 --resume; then
  same "-np 2 to step 20, resumed with -np 1 to 40 = -np 1" resumed
else
  echo "mpi: FAILED: the stop-and-resume runs ($D/resumed.log)"
  failed=$((failed + 1))
fi
if [ -x ./phd_train ]; then
  if OMP_NUM_THREADS=2 ./phd_train "${ARGS[@]}" --steps 40 --out "$D/plain.safetensors" --checkpoint "$D/plain.ckpt" > "$D/plain.log" 2>&1; then
    same "the default build's ./phd_train (no MPI, 2 threads) = -np 1" plain
  else
    echo "mpi: FAILED: ./phd_train ($D/plain.log)"
    failed=$((failed + 1))
  fi
else
  echo "mpi: SKIPPED: no ./phd_train of the default build to compare with"
fi
# The comparison is not vacuous: other micro-batches (other additions) give other weights.
if train other 2 40 --micro-batches 2 && ! cmp -s "$D/np1.safetensors" "$D/other.safetensors"; then
  echo "mpi: PASSED: --micro-batches 2 gives other weights (the check can fail)"
  passed=$((passed + 1))
else
  echo "mpi: FAILED: --micro-batches 2 run failed or gave the same weights ($D/other.log)"
  failed=$((failed + 1))
fi
echo "mpi: $passed passed, $failed failed"
[ "$failed" -eq 0 ]
