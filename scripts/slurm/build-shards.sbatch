#!/bin/bash
# One array task per shard: points, then views, of slice $SLURM_ARRAY_TASK_ID of $SLURM_ARRAY_TASK_COUNT.
# Submit:   sbatch --array=0-31 scripts/slurm/build-shards.sbatch /shared/objaverse /shared/mvp
# Then:     sbatch --dependency=afterok:<job id> scripts/slurm/merge.sbatch /shared/mvp
# A resubmitted or requeued task resumes its own shard (each stage resumes from its ledger; one
# writer per output is enforced by a lock beside it, so a duplicate task exits with the holder named).
#SBATCH --job-name=mvp-shards
#SBATCH --cpus-per-task=8
#SBATCH --mem=32G
#SBATCH --time=12:00:00
#SBATCH --requeue
set -euo pipefail
SRC=${1:?objaverse root (or builtin:pybullet)}
DATA=${2:?shared output folder}
I=${SLURM_ARRAY_TASK_ID:?run as an array job}
N=${SLURM_ARRAY_TASK_COUNT:?run as an array job}
MVP=${MVP:-.venv/bin/mvpdata}
mkdir -p "$DATA"
$MVP build-objaverse --source "$SRC" --out "$DATA/points-$I.zarr" --shard "$I/$N" --workers "$SLURM_CPUS_PER_TASK" --quiet
$MVP render-views --points "$DATA/points-$I.zarr" --out "$DATA/views-$I.zarr" --renders 2 --workers "$SLURM_CPUS_PER_TASK" --quiet
