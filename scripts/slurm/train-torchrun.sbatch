#!/bin/bash
# train mae (or train policy) on several nodes x GPUs with torchrun; every node reads the same
# shared stores and the run folder lives on the shared file system (rank 0 writes it).
# Submit:  sbatch --nodes=2 scripts/slurm/train-torchrun.sbatch /shared/mvp
# --batch-size is per process; RVT's per-sample learning rate is multiplied by batch x processes.
# Resubmitting resumes from the run folder's checkpoint, whatever the number of nodes.
#SBATCH --job-name=mvp-train
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=8
#SBATCH --cpus-per-task=64
#SBATCH --time=48:00:00
#SBATCH --requeue
set -euo pipefail
DATA=${1:?shared data folder}
MVP_PY=${MVP_PY:-.venv/bin/python}
HEAD=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
srun $MVP_PY -m torch.distributed.run --nnodes "$SLURM_NNODES" --nproc-per-node "${GPUS_PER_NODE:-8}" \
  --rdzv-backend c10d --rdzv-endpoint "$HEAD:29500" --rdzv-id "$SLURM_JOB_ID" \
  -m mvpdata train mae --views "$DATA/views-*.zarr" --out "$DATA/runs/mae-3dmvp" --arch 3dmvp \
  --batch-size 3 --epochs 15 --precision bf16 --device cuda --workers 8 --quiet
