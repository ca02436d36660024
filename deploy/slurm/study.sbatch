#!/bin/bash
# One shard of a study per array task. Submit from the repository root:
#
#   sbatch --array=0-3 deploy/slurm/study.sbatch studies/wall_offsets.toml /shared/studies/wall_offsets
#
# Each task takes shard SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN of
# SLURM_ARRAY_TASK_COUNT (sim reads them); a task that is requeued or
# resubmitted skips the cells whose report is already complete. When the
# array is done:
#
#   sim study merge /shared/studies/wall_offsets
#
# SIM names the sim executable (default: target/release/sim); OUT must be on
# a file system every node sees.
#SBATCH --job-name=cleanbot-study
#SBATCH --cpus-per-task=1
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail
STUDY=${1:?usage: sbatch --array=0-N deploy/slurm/study.sbatch STUDY.toml OUT}
OUT=${2:?usage: sbatch --array=0-N deploy/slurm/study.sbatch STUDY.toml OUT}
SIM=${SIM:-target/release/sim}
exec "$SIM" study "$STUDY" --out "$OUT" --workers "${SLURM_CPUS_PER_TASK:-1}" --quiet
