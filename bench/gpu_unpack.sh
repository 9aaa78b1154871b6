#!/usr/bin/env bash
# On the GPU machine, run from the carried work tree once every chunk of one bench/stage_gpu.sh set
# lies in DIR (default /tmp/stage): unpacks it into /tmp (site/, or mjsite/ and mjback/). When site/
# came, it also lays catwarp's four packages into /tmp/site as pip would (catwarp.kernels from
# kernels/, ...) and copies bench/, tests/ and pyproject.toml to /tmp/repo, leaving catwarp/ out:
# run from a folder holding catwarp/, `python3 -m` would import that source folder, which has no
# catwarp.kernels. Afterwards: cd /tmp/repo && export PYTHONPATH=/tmp/site
set -euo pipefail
dir=${1:-/tmp/stage}
cat "$dir"/part-* | xz -d | tar -x -C /tmp
[ -d /tmp/mjsite ] && touch /tmp/mjsite/.complete  # gpu_evidence.sh's peer phase waits for it
if [ -d /tmp/site/warp ] && [ ! -d /tmp/site/catwarp ]; then
  cp -r catwarp /tmp/site/catwarp
  for d in kernels robots tasks; do cp -r "$d" "/tmp/site/catwarp/$d"; done
  mkdir -p /tmp/repo && cp -r bench tests pyproject.toml /tmp/repo/
fi
(cd /tmp && PYTHONPATH=/tmp/site python3 -c "import catwarp.kernels, warp, mujoco_warp; print('catwarp on warp', warp.__version__, 'mujoco_warp', mujoco_warp.__version__)")
