#!/usr/bin/env bash
# Issue 3's GPU evidence in one go, on a machine staged as bench/README.md says (catwarp's site
# folder on PYTHONPATH, mjlab's in $MJSITE and $MJBACK). Writes everything under $1.
#   bench/gpu_evidence.sh /tmp/gout
set -uo pipefail
out=${1:?output folder}
mkdir -p "$out"
: "${MJSITE:=/tmp/mjsite}" "${MJBACK:=/tmp/mjback}" "${TRAIN_S:=240}"
step() { echo "== $(date +%T) $*" | tee -a "$out/steps.txt"; }
step "CUDA-graph tests"
CUDA_VISIBLE_DEVICES=0 python3 -m pytest -q -p no:cacheprovider tests/test_cuda_graphs.py > "$out/gpu_tests.txt" 2>&1
echo "rc=$?" >> "$out/gpu_tests.txt"
step "throughput"
python3 -m catwarp.cli bench throughput --nworld 1024 4096 8192 16384 --steps "${STEPS:-100}" --out "$out/throughput.json" > "$out/throughput.txt" 2>&1
step "mjlab side by side"
python3 bench/peers/compare.py --nworld 4096 8192 --mjlab-path "$MJSITE" --mjlab-fallback "$MJBACK" \
  --catwarp-json "$out/throughput.json" --iterations 5 --out "$out/peer_mjlab.json" > "$out/peer.txt" 2>&1
if [ "$TRAIN_S" -gt 0 ]; then
  step "training with CUDA graphs, ${TRAIN_S} s"
  python3 bench/train_eval.py --nworld 4096 --max-time-s "$TRAIN_S" --out "$out/train" > "$out/train.txt" 2>&1
fi
step "done"
