#!/bin/bash
# The runs of one study as a Slurm array: array task I runs line I (counting from 0) of
# `mvpdata study STUDY --print-commands`, one `mvpdata run ... --record results/...` a row and
# seed, which leaves that run's record under results/. Without an array task id the job runs
# every missing run of the study one after another (`mvpdata study STUDY`).
#   S=studies/paper-comparison.toml
#   n=$(.venv/bin/mvpdata study $S --print-commands | wc -l)
#   sbatch --array=0-$((n - 1)) scripts/slurm/study.sbatch $S
#   .venv/bin/mvpdata report $S                      # once the records are in
# Runs of one seed share their upstream stages (seed s's demonstrations, a pretraining two rows
# use): two tasks that reach one of them at once meet at its writer lock, and the later one waits
# for the first to finish it (it retries every RETRY_S seconds, up to TRIES times) and then finds
# it up to date. Options after STUDY reach every run (`mvpdata study` or `run` takes them): --set
# of how a stage runs only (device, workers, quiet, log_every, ckpt_every: e.g. --set
# policy.device=cuda, submitted with --gpus=1; none enters a record's settings hash),
# --rebuild-changed, --dry-run.
# A requeued task resumes its run; a finished one is up to date.
#SBATCH --job-name=mvp-study
#SBATCH --cpus-per-task=4
#SBATCH --mem=16G
#SBATCH --time=4:00:00
#SBATCH --requeue
set -euo pipefail
STUDY=${1:?study file}
shift
MVP=${MVP:-.venv/bin/mvpdata}
RETRY_S=${RETRY_S:-120}
TRIES=${TRIES:-60}
if [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
  exec $MVP study "$STUDY" "$@"
fi
I=$SLURM_ARRAY_TASK_ID
# the options are checked as `mvpdata study` checks them (a --set of anything but how a stage runs
# is refused: the run would not be the study's), then given to the run
$MVP study "$STUDY" --print-commands "$@" >/dev/null
LINE=$($MVP study "$STUDY" --print-commands | sed -n "$((I + 1))p")
if [ -z "$LINE" ]; then
  echo "study: array task $I: $STUDY has fewer runs ($($MVP study "$STUDY" --print-commands | wc -l))" >&2
  exit 2
fi
eval "ARGV=($LINE)"  # the line is shell-quoted (shlex.join)
for ((t = 1; t <= TRIES; t++)); do
  LOG=$(mktemp)
  if $MVP "${ARGV[@]:1}" "$@" 2>&1 | tee "$LOG"; then rm -f "$LOG"; exit 0; fi
  if ! grep -q "another mvpdata process is writing it" "$LOG"; then rm -f "$LOG"; exit 1; fi
  rm -f "$LOG"
  echo "study: a shared stage is being written by another task; retry $t of $TRIES in ${RETRY_S}s" >&2
  sleep "$RETRY_S"
done
exit 1
