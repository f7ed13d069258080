#!/usr/bin/env bash
# tests/mpi/bench.sh — training throughput (samples/s) of the shipped PointDiT configuration
# (read from weights/pointdit.safetensors; batch 32 in 2 micro-batches): 1 rank with one OpenMP thread, 2
# ranks with one thread each, and 1 process with 2 threads (phd_train's default); plus 1
# process with 2 threads and --micro-batches 1 (one tape, the ops parallel inside). Each run
# is phd_train's own figure over its steps alone (no start-up, checkpoint or validation). `make bench` runs it (skipped without OpenMPI).
# BENCH_STEPS (default 20) steps per run.
set -uo pipefail
cd "$(dirname "$0")/../.."
echo "== training throughput over MPI (tests/mpi/bench.sh)"
if ! command -v mpirun > /dev/null || ! command -v mpicxx > /dev/null; then
  echo "skipped: no mpirun / mpicxx (apt-get install libopenmpi-dev openmpi-bin)"
  exit 0
fi
BIN=build/release-mpi/phd_train
make MPI=1 "$BIN" > build/mpi-build.log 2>&1 || {
  echo "make MPI=1 failed (build/mpi-build.log)"
  exit 1
}
if [ "$(id -u)" = 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
D=build/mpi-bench
mkdir -p "$D"
STEPS=${BENCH_STEPS:-20}
# The shipped weights' configuration, read from their safetensors header's metadata.
CONFIG=$(head -c 4096 weights/pointdit.safetensors | tr -d '\\' | grep -ao '"config":"{[^}]*}' || true)
cfg() { echo "$CONFIG" | grep -o "\"$1\":[0-9]*" | cut -d: -f2; }
if [ -z "$(cfg width)" ] || [ -z "$(cfg depth)" ] || [ -z "$(cfg heads)" ] || [ -z "$(cfg mlp_ratio)" ] || [ -z "$(cfg shape_dims)" ]; then
  echo "tests/mpi/bench.sh: cannot read the network configuration from weights/pointdit.safetensors" >&2
  exit 1
fi
echo "configuration (weights/pointdit.safetensors): width $(cfg width), depth $(cfg depth), heads $(cfg heads), mlp ratio $(cfg mlp_ratio)"
ARGS=(--width "$(cfg width)" --depth "$(cfg depth)" --heads "$(cfg heads)" --mlp-ratio "$(cfg mlp_ratio)" --shape-dims "$(cfg shape_dims)" --steps "$STEPS" --batch 32 --val-every 1000000 --val-frames 1 --checkpoint-every 1000000 --out "$D/w.safetensors"
  --checkpoint "$D/c.ckpt")
echo "machine: $(nproc) cores; load before: $(cut -d' ' -f1-3 /proc/loadavg)"
# run LABEL NP THREADS MICRO: one run, its samples/s line.
run() {
  local log="$D/run.log"
  if OMP_NUM_THREADS=$3 mpirun --oversubscribe --bind-to none -np "$2" "$BIN" "${ARGS[@]}" --micro-batches "$4" > "$log" 2>&1; then
    printf '%-52s %s\n' "$1" "$(grep -E 'samples/s on' "$log" | tail -1 | sed -E 's/.*: ([0-9.]+ samples\/s).*; (the gradient sum .*)/\1 (\2)/')"
  else
    echo "$1: failed ($log)"
  fi
}
run "1 rank x 1 thread, 2 micro-batches" 1 1 2
run "2 ranks x 1 thread, 2 micro-batches" 2 1 2
run "1 process x 2 threads, 2 micro-batches (the default)" 1 2 2
run "1 process x 2 threads, 1 micro-batch" 1 2 1
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
