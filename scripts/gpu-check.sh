#!/usr/bin/env bash
# At most 8 minutes on one GPU: render path, train mae / train policy throughput, peak memory and
# MFU per architecture in bf16, and a short run whose loss must fall. Figures go to $OUT (or
# ./gpu-check): gpu-check.md and gpu-check.json. Copy them into docs/benchmarks.md with the GPU's name.
#   bash scripts/gpu-check.sh            (after scripts/setup.sh; a CUDA build of torch is needed)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
OUT=${OUT:-gpu-check}
mkdir -p "$OUT"
timeout 480 "$PY" scripts/gpu_check.py --out "$OUT" --device "${DEVICE:-cuda}" ${QUICK:+--quick}
