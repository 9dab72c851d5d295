#!/bin/bash
# Training seeds of one committed pipeline file as a Slurm array: array task I trains stage $STAGE
# (default: policy) with seed I and writes it, and every later stage that reads it (the eval), to
# "<out>-seedI"; the stages before it (demonstrations, a pretrained encoder) are shared, read only.
# Without --array the job runs the whole file as committed (its own seed): submit that first, so
# the shared stages exist before the array tasks start:
#   P=pipelines/compare.toml
#   jid=$(sbatch --parsable scripts/slurm/seeds.sbatch $P --variant scratch,5demos)
#   sbatch --dependency=afterok:$jid --array=1-19 scripts/slurm/seeds.sbatch $P --variant scratch,5demos
#   .venv/bin/mvpdata analyze evals "scratch=runs/eval-compare-scratch-5demos,runs/eval-compare-scratch-5demos-seed*"
# A study's runs (rows x seeds, each leaving a record): scripts/slurm/study.sbatch.
# Options after the file go to `mvpdata run` (e.g. --set policy.device=cuda --set eval.device=cuda);
# the job asks for no GPU itself (a CPU cluster has none to give): for cuda, ask for one when you
# submit (sbatch --gpus=1 ...), and the task refuses to start a cuda run without one.
# A requeued or resubmitted task resumes its run from its checkpoint; a finished one is up to date.
#SBATCH --job-name=mvp-seeds
#SBATCH --cpus-per-task=4
#SBATCH --mem=16G
#SBATCH --time=4:00:00
#SBATCH --requeue
set -euo pipefail
PIPE=${1:?pipeline file}
shift
STAGE=${STAGE:-policy}
MVP=${MVP:-.venv/bin/mvpdata}
MVP_PY=${MVP_PY:-.venv/bin/python}
if [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
  exec $MVP run "$PIPE" "$@"
fi
I=$SLURM_ARRAY_TASK_ID
case " $* " in
  *device=cuda*)
    if [ -z "${CUDA_VISIBLE_DEVICES:-}" ] && [ -z "${SLURM_GPUS_ON_NODE:-}" ] && [ -z "${SLURM_JOB_GPUS:-}" ]; then
      echo "seeds: a cuda run but no GPU was allocated: submit with sbatch --gpus=1 (or drop device=cuda)" >&2
      exit 2
    fi ;;
esac
# only the reseeded stage and those after it: the shared ones are the first job's
ONLY=$($MVP_PY -c 'import sys
from mvpdata.cli import main
from mvpdata.experiments.variants import reseed
print(",".join(reseed(sys.argv[1], main, sys.argv[2], int(sys.argv[3]))[1]))' "$PIPE" "$STAGE" "$I")
exec $MVP run "$PIPE" --reseed "$STAGE=$I" --only "$ONLY" "$@"
