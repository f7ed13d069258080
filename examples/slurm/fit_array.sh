#!/bin/bash
# Many videos as a Slurm job array: task I of N runs the jobs whose number is I modulo N.
#   sbatch examples/slurm/fit_array.sh videos.jobs        (from the repository root)
# videos.jobs: one video per line, e.g.
#   keypoints=vids/a/kp camera=vids/a/camera.json calibration=vids/a/rest.json height=1.80 out=fits/a
# Each job leaves fits/a.status.json and fits/a.log; resubmitting the same array redoes only
# the jobs that are not done. A task's exit status is non-zero when one of its jobs failed.
# One core per task: many single-threaded shards fill a cluster best (docs/scaling.md §5).
#SBATCH --job-name=phd-fit
#SBATCH --array=0-99
#SBATCH --cpus-per-task=1
#SBATCH --mem=1G
#SBATCH --time=04:00:00
#SBATCH --output=logs/phd-fit-%A_%a.out
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
JOBS=${1:-videos.jobs}
exec ./phd_fit --jobs "$JOBS" --shard "$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT" --threads "${SLURM_CPUS_PER_TASK:-1}" --no-images
