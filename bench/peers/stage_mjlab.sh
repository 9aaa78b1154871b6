#!/usr/bin/env bash
# Install mjlab 1.6.0 and what it needs beyond the GPU machine's image, for Python 3.12 on
# x86_64, into two folders under $1 (bench/stage_gpu.sh --with-mjlab packs them). mjlab is a
# benchmark peer only: nothing of it is a catwarp dependency.
#   $1/mjsite  mjlab, its mujoco and mujoco-warp (3.11, not catwarp's 4.x), rsl-rl, tensordict, ...:
#              put before catwarp's site folder on PYTHONPATH
#   $1/mjback  small generic libraries: appended to sys.path, so the image's own copies win
# warp-lang (>= 1.14) and tyro come from catwarp's site folder. Left out: torch, numpy, scipy,
# matplotlib, tensorboard, onnx (in the image), torchrunx (mjlab's multi-GPU launcher, unused here),
# and wandb, imageio-ffmpeg, mediapy, IPython (video and W&B only: mjlab_g1.py stands in for them).
set -euo pipefail
dest=${1:?destination folder}
wheels=$(mktemp -d)
trap 'rm -rf "$wheels"' EXIT
plat=(--python-version 3.12 --only-binary=:all: --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64
  --platform manylinux2014_x86_64 --platform any)
get() { python3 -m pip download -q --no-deps "${plat[@]}" -d "$wheels/$1" "${@:2}"; }
get front mjlab==1.6.0 mujoco==3.11.0 mujoco-warp==3.11.0 rsl-rl-lib==5.4.2 tensordict==0.15.7 \
  pyvers==0.2.3 mjviser==0.0.14
get back viser==1.1.1 msgspec==0.23.0 websockets==16.1.1 zstandard==0.26.0 imageio==2.38.2 \
  trimesh==5.2.5 prettytable==3.19.0 wcwidth==0.9.6 GitPython==3.2.1 gitdb==4.0.12 smmap==5.0.3 \
  cloudpickle==3.1.3 etils==1.15.0 glfw==2.11.1 pyopengl==3.1.10 absl-py==2.5.1 zipp==3.23.0 \
  importlib-resources==6.5.2
for part in front:mjsite back:mjback; do
  python3 -m pip install -q --no-index --no-deps --no-compile "${plat[@]}" --target "$dest/${part#*:}" \
    "$wheels/${part%%:*}"/*.whl
done
du -sh "$dest/mjsite" "$dest/mjback"
