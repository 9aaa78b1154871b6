#!/usr/bin/env bash
# Everything a GPU lease carries, made again in a fresh checkout (.whl/ is git-ignored, so a new
# checkout has none of it): the big wheels (STAGE_WHEELS, the script that fills .whl/1..3; skipped
# when they are there), the staged chunks beside room for .whl/pc (bench/stage_gpu.sh with
# STAGE_BESIDE_MIB=2), the prebuilt Warp binaries of every registered GPU task with this commit in
# .whl/pc/source (bench/gpu_caches.sh prebuild), and a check that each chunk fits one call with the
# tracked tree and .whl/pc. About 5 minutes on 2 cores; bench/README.md, "A lease, step by step".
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
tree=$(git ls-files -z | xargs -0 du -cb | tail -n 1 | cut -f1)
pc=$(du -cb .whl/pc | tail -n 1 | cut -f1)
limit=$((63 * 1024 * 1024)) most=0  # 64 MiB a call, less the 1 MiB of margin that bench/lease_plan.py keeps
for chunk in .whl/g[0-9]*; do
  total=$((tree + pc + $(du -cb "$chunk" | tail -n 1 | cut -f1)))
  [ "$total" -le "$limit" ] || { echo "restage: $chunk with .whl/pc and the tree is $total bytes, over $limit" >&2; exit 1; }
  [ "$total" -le "$most" ] || most=$total
done
echo "restage: $(ls -d .whl/g[0-9]* | wc -l) chunks; the largest with .whl/pc and the tree leaves $((limit - most)) bytes"
