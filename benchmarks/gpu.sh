#!/usr/bin/env bash
# The learner on a CUDA GPU: the throughput benchmark on the device, then a paper-length IMAGINE run
# (100,200 episodes, the defaults) for as long as the time limit allows, with its eval.csv and progress.csv
# in $OUT (or runs/gpu). Needs torch with CUDA and the package's dependencies installed (on a machine
# without stable-baselines3, gymnasium or pymunk, install their wheels first; see the README's GPU section).
#
# Usage: bash benchmarks/gpu.sh [seconds for the long run, default 300]
set -euo pipefail
cd "$(dirname "$0")/.."
LONG_RUN_SECONDS=${1:-300}
OUTPUT=${OUT:-runs/gpu}
mkdir -p "$OUTPUT"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
python3 -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda, 'bf16', torch.cuda.is_bf16_supported())"
python3 benchmarks/loop_throughput.py --device cuda --torch-threads 4 | tee "$OUTPUT/loop_throughput.txt"
# A paper-length run; stopped at the limit, its periodic evaluations say how far it got.
timeout "$LONG_RUN_SECONDS" python3 examples/train_imagine.py --device cuda --torch-threads 4 --total-episodes 100200 \
    --eval-freq 6000 --eval-episodes 2 --checkpoint-freq 0 --no-progress-bar --output-dir "$OUTPUT/paper_run" \
    | tee "$OUTPUT/paper_run.log" || true
