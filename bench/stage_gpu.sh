#!/usr/bin/env bash
# Pack what the GPU machine lacks into three chunks of <= 60 MiB under .whl/s1..s3 (git-ignored):
# warp-lang, mujoco(-core), mujoco-warp, tyro and its two needs, pytest (for the CUDA-only tests), and the G1 files of
# example-robot-data laid out as the package installs them (the whole wheel is 131 MB).
# Run ../shared/device/stage-wheels first (it fills .whl/1..3).
# On the GPU machine, after copying each chunk to /tmp/stage:
#   cat /tmp/stage/part-* | tar -x -C /tmp/wheels
#   pip install --no-index --no-deps --target /tmp/site /tmp/wheels/*.whl
#   cp -r /tmp/wheels/erd/cmeel.prefix /tmp/site/
#   pip install --no-build-isolation --no-deps --no-index --target /tmp/site .
set -euo pipefail
cd "$(dirname "$0")/.."
erd=$(python3 -c "from catwarp.robots.urdf import robots_root; print(robots_root())")
work=.whl/all
rm -rf "$work" .whl/s1 .whl/s2 .whl/s3 && mkdir -p "$work/erd/cmeel.prefix/share/example-robot-data/robots"
cat .whl/[0-9]/part-* | tar -x -C "$work"
rm -f "$work"/mujoco_studio-*.whl  # only the viewer needs it
for p in tyro==1.0.17 docstring-parser==0.18.0 typeguard==4.7.0 pytest==9.0.3 pluggy==1.7.0 iniconfig==2.3.1; do
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --platform any -d "$work" "$p"
done
cp -r "$erd/g1_description" "$work/erd/cmeel.prefix/share/example-robot-data/robots/"
tar -C "$work" -cf .whl/bundle.tar .
split -b 60M -d -a 2 .whl/bundle.tar .whl/part-
i=0
for f in .whl/part-*; do i=$((i+1)); mkdir -p ".whl/s$i"; mv "$f" ".whl/s$i/"; done
rm -rf "$work" .whl/bundle.tar
du -sh .whl/s*
