#!/bin/bash
# PointDiT training over MPI under Slurm: 8 ranks of one core each, each step's 8
# micro-batches shared between them (docs/scaling.md). The weights are those of
#   ./phd_train --micro-batches 8 ...   on one process, bit for bit.
# Build first: make MPI=1 (build/release-mpi/phd_train). Resubmit with --resume to go on.
#   sbatch examples/slurm/train_mpi.sh [--resume]
#SBATCH --job-name=phd-train
#SBATCH --ntasks=8
#SBATCH --cpus-per-task=1
#SBATCH --mem-per-cpu=2G
#SBATCH --time=24:00:00
#SBATCH --output=logs/phd-train-%j.out
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
export OMP_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
exec mpirun build/release-mpi/phd_train --micro-batches 8 --checkpoint out/train/pointdit.ckpt --out out/train/pointdit.safetensors "$@"
