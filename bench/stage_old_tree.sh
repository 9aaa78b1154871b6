#!/usr/bin/env bash
# Pack an older commit's library (catwarp/, kernels/, robots/, tasks/) into .whl/old/REV.tgz, so that
# the GPU machine can time it beside the working tree in one call (a speed check against a commit):
#   bash bench/stage_old_tree.sh abb075b
# On the machine, after gpu_unpack.sh, with .whl/old carried:
#   bash bench/old_site.sh .whl/old/abb075b.tgz     # -> /tmp/site_old: /tmp/site's packages, the old catwarp
#   cd /tmp && PYTHONPATH=/tmp/site_old python3 -m catwarp.cli bench throughput --nworld 4096 8192 ...
# (an old tree whose throughput bench is still inside the library, as abb075b's catwarp/benchmark.py).
set -euo pipefail
cd "$(dirname "$0")/.."
rev=${1:?commit}
mkdir -p .whl/old
git archive --format=tar "$rev" catwarp kernels robots tasks | gzip -6 > ".whl/old/$rev.tgz"
ls -la ".whl/old/$rev.tgz"
