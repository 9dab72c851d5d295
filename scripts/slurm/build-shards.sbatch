#!/bin/bash
# One array task per shard: points, then views, of slice $SLURM_ARRAY_TASK_ID of N, the build's
# number of shards, given as the third argument: it is fixed by the build, not by the array's size,
# so that one failed slice can be rerun alone with the same N (a one-task array has COUNT 1).
# Submit:   sbatch --array=0-31 scripts/slurm/build-shards.sbatch /shared/objaverse /shared/mvp 32
# Rerun 7:  sbatch --array=7 scripts/slurm/build-shards.sbatch /shared/objaverse /shared/mvp 32
# Then:     sbatch --dependency=afterok:<job id> scripts/slurm/merge.sbatch /shared/mvp
# Optional 4th argument: a selection file written once by `build-objaverse --select-to` (a task then
# reads only its slice of it: no annotations, no path index); SAMPLES_PER_SHARD, if set, fixes
# render-views' shard of samples (by default it grows with the store: docs/views.md).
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
N=${3:?the number of shards of the build (e.g. 32), the same for every task and rerun}
I=${SLURM_ARRAY_TASK_ID:?run as an array job: sbatch --array=0-$((N - 1)) ...}
if [ "$I" -ge "$N" ]; then
  echo "build-shards: array task $I is not a slice of $N (slices are 0 to $((N - 1)))" >&2
  exit 2
fi
SEL=${4:-}
MVP=${MVP:-.venv/bin/mvpdata}
mkdir -p "$DATA"
$MVP build-objaverse --source "$SRC" ${SEL:+--uids "$SEL"} --out "$DATA/points-$I.zarr" --shard "$I/$N" \
  --workers "$SLURM_CPUS_PER_TASK" --quiet
$MVP render-views --points "$DATA/points-$I.zarr" --out "$DATA/views-$I.zarr" --renders 2 \
  ${SAMPLES_PER_SHARD:+--samples-per-shard "$SAMPLES_PER_SHARD"} --workers "$SLURM_CPUS_PER_TASK" --quiet
