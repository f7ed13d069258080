#!/usr/bin/env bash
# tests/mpi/bench_jobs.sh — fitting many videos on this machine: JOBS copies of the demo video
# (48 frames, default settings, no images) as one shard with 2 threads against two shards of
# one thread each at once (GNU parallel's way, here with two background processes). Needs
# ./phd_fit (make). Prints videos/s and frames/s for each.
set -uo pipefail
cd "$(dirname "$0")/../.."
N=${JOBS:-4}
D=build/jobs-bench
rm -rf "$D" && mkdir -p "$D"
demo=examples/demo/subject_00
for i in $(seq 0 $((N - 1))); do
  echo "keypoints=$demo/frames camera=$demo/camera.json calibration=$demo/calibration.json subject=$demo/subject.json out=$D/one/v$i"
done > "$D/one.jobs"
sed "s#$D/one/#$D/two/#" "$D/one.jobs" > "$D/two.jobs"
frames=$(ls $demo/frames | wc -l)
echo "== fitting $N videos of $frames frames (tests/mpi/bench_jobs.sh); load before: $(cut -d' ' -f1-3 /proc/loadavg)"
t0=$(date +%s.%N)
./phd_fit --jobs "$D/one.jobs" --threads 2 --no-images > "$D/one.log" 2>&1 || echo "one shard: a job failed ($D/one.log)"
t1=$(date +%s.%N)
./phd_fit --jobs "$D/two.jobs" --shard 0/2 --threads 1 --no-images > "$D/two0.log" 2>&1 &
p=$!
./phd_fit --jobs "$D/two.jobs" --shard 1/2 --threads 1 --no-images > "$D/two1.log" 2>&1 || echo "shard 1/2: a job failed"
wait $p || echo "shard 0/2: a job failed"
t2=$(date +%s.%N)
awk -v a="$t0" -v b="$t1" -v c="$t2" -v n="$N" -v f="$frames" 'BEGIN {
  printf "1 shard x 2 threads   %6.1f s  %5.3f videos/s  %5.1f frames/s\n", b - a, n / (b - a), n * f / (b - a);
  printf "2 shards x 1 thread   %6.1f s  %5.3f videos/s  %5.1f frames/s\n", c - b, n / (c - b), n * f / (c - b) }'
echo "per job (seconds in the status files): $(grep -h '"seconds"' $D/one/*.status.json | tr -dc '0-9.\n ' | tr '\n' ' ')"
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
