#!/usr/bin/env bash
# Everything a GPU lease carries, made again in a fresh checkout (.whl/ is git-ignored, so a new
# checkout has none of it): the big wheels (STAGE_WHEELS, the script that fills .whl/1..3; skipped
# when they are there), the staged chunks beside room for .whl/pc (bench/stage_gpu.sh with
# STAGE_BESIDE_MIB=2), the prebuilt Warp binaries of every registered GPU task with this commit in
# .whl/pc/source (bench/gpu_caches.sh prebuild), and a check that bench/lease_plan.py can place
# every chunk and .whl/pc beside the tracked tree. About 5 minutes on 2 cores; bench/README.md, "A
# lease, step by step".
set -euo pipefail
cd "$(dirname "$0")/.."
if ! compgen -G ".whl/1/part-*" > /dev/null; then
  bash "${STAGE_WHEELS:?the script that stages the big wheels into .whl/1..N}"
fi
STAGE_BESIDE_MIB=${STAGE_BESIDE_MIB:-2} bash bench/stage_gpu.sh
kc=$(mktemp -d)
KCACHE_ROOT="$kc/kcache" bash bench/gpu_caches.sh prebuild .whl/pc g1-rough solo12-flat g1-flat g1-box
rm -rf "$kc"
git rev-parse HEAD > .whl/pc/source
# the check: bench/lease_plan.py fits every chunk beside the tracked tree and .whl/pc in some call
# (with the first chunk that has room, or one of its own), or fails naming what does not fit
calls=$(python3 bench/lease_plan.py --job true | grep -c '^call ')
echo "restage: $(ls -d .whl/g[0-9]* | wc -l) chunks, $calls staging calls (python3 bench/lease_plan.py)"
