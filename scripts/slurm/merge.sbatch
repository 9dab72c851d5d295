#!/bin/bash
# After every shard has finished: check the views shards, or merge the point shards into one store.
# Training reads the views shards as one dataset without a merge (train mae --views 'DATA/views-*.zarr').
#SBATCH --job-name=mvp-merge
#SBATCH --cpus-per-task=4
#SBATCH --mem=16G
#SBATCH --time=4:00:00
set -euo pipefail
DATA=${1:?shared output folder}
MVP=${MVP:-.venv/bin/mvpdata}
$MVP manifest verify "$DATA"/views-*.zarr
$MVP merge "$DATA/points-*.zarr" --out "$DATA/points.zarr" --quiet
