#!/bin/bash
# train mae (or train policy) on several nodes x GPUs with torchrun; every node reads the same
# shared stores and the run folder lives on the shared file system (rank 0 writes it).
# Submit:  sbatch --nodes=2 scripts/slurm/train-torchrun.sbatch /shared/mvp
# The global batch (GLOBAL_BATCH, default 48 = 2 nodes x 8 GPUs x 3) is what the run is: each
# process takes GLOBAL_BATCH / processes (--batch-size is per process), so a resubmission on
# another number of nodes resumes the run exactly from its checkpoint; mvpdata refuses a resume
# under another global batch. RVT's per-sample learning rate is multiplied by the global batch.
#SBATCH --job-name=mvp-train
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=8
#SBATCH --cpus-per-task=64
#SBATCH --mem=0
#SBATCH --time=48:00:00
#SBATCH --requeue
# --mem=0: all of each node's memory (the loaders of 8 processes); set a number on shared nodes.
set -euo pipefail
DATA=${1:?shared data folder}
MVP_PY=${MVP_PY:-.venv/bin/python}
GPUS=${GPUS_PER_NODE:-8}
GLOBAL_BATCH=${GLOBAL_BATCH:-48}
PROCS=$((SLURM_NNODES * GPUS))
if [ $((GLOBAL_BATCH % PROCS)) -ne 0 ]; then
  echo "train-torchrun: GLOBAL_BATCH $GLOBAL_BATCH does not split over $PROCS processes" >&2
  exit 2
fi
# sed reads every line: `head -n 1` closes the pipe early and, under pipefail, a long list dies of SIGPIPE (141)
HEAD=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | sed -n 1p)
# a port of the job's own: two jobs whose head is one node must not meet at one rendezvous port
PORT=$((20000 + SLURM_JOB_ID % 20000))
# Slurm 22.05 and later no longer pass sbatch's --cpus-per-task on to srun: say it again
export SRUN_CPUS_PER_TASK=$SLURM_CPUS_PER_TASK
srun --cpus-per-task "$SLURM_CPUS_PER_TASK" $MVP_PY -m torch.distributed.run --nnodes "$SLURM_NNODES" \
  --nproc-per-node "$GPUS" --rdzv-backend c10d --rdzv-endpoint "$HEAD:$PORT" --rdzv-id "$SLURM_JOB_ID" \
  -m mvpdata train mae --views "$DATA/views-*.zarr" --out "$DATA/runs/mae-3dmvp" --arch 3dmvp \
  --batch-size $((GLOBAL_BATCH / PROCS)) --epochs 15 --precision bf16 --device cuda --workers 8 --quiet
