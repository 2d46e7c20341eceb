#!/usr/bin/env bash
# The SAM proposer on a GPU, in a few minutes: official generator vs sgcli (before/after issue 16)
# at 16x16 and 32x32 points in float32 (mask identity), sgcli with the encoder under bf16
# autocast (faster, not bit-identical), and points_per_batch against time.
#
#   bash benchmarks/gpu_sam.sh                      # on a GPU machine: DEVICE=cuda
#   DEVICE=cpu QUICK=1 bash benchmarks/gpu_sam.sh   # the same steps, tiny, on a CPU (a smoke test)
#
# Writes every step's output to $OUT (default: benchmarks/out-gpu-sam/) and to the terminal.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-.venv/bin/python}
[ -x "$PYTHON" ] || PYTHON=python
DEVICE=${DEVICE:-cuda}
OUT=${OUT:-benchmarks/out-gpu-sam}
mkdir -p "$OUT"
if [ "${QUICK:-0}" = 1 ]; then
  SIDES="4"; SIZE="--size 320 --model tiny"; SWEEP="8,16"
else
  SIDES="16 32"; SIZE=""; SWEEP="16,32,64,128,256"
fi
step() {  # name, then bench_sam.py arguments
  local name=$1; shift
  echo "== $name: bench_sam.py $*" | tee "$OUT/$name.txt"
  "$PYTHON" benchmarks/bench_sam.py --device "$DEVICE" $SIZE "$@" 2>&1 | tee -a "$OUT/$name.txt"
}
"$PYTHON" -c "import torch; print('torch', torch.__version__, 'cuda', torch.cuda.is_available(), torch.cuda.get_device_name() if torch.cuda.is_available() else '')" | tee "$OUT/device.txt"
for side in $SIDES; do
  step "compare-${side}x${side}" --points-per-side "$side" --rerun-before
done
first=${SIDES%% *}
if [ "$DEVICE" != cpu ]; then  # sgcli refuses encoder autocast on a CPU (docs/propose.md)
  step "autocast-bf16-${first}x${first}" --points-per-side "$first" --encoder-autocast bf16
fi
step "batch-sweep" --points-per-side "$first" --sweep "$SWEEP"
echo "outputs in $OUT"
