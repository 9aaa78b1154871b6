#!/usr/bin/env bash
# Pack what the GPU machine lacks, installed for its Python 3.12 and xz-compressed, into chunks of
# equal chunks under .whl/g1, g2, ..., each small enough to travel with the work tree (a call carries
# at most 64 MiB in all; git-ignored;
# STAGE_PREFIX=c names them c1, c2, ...):
#   site/    warp-lang, mujoco(-core), mujoco-warp, tyro and its two needs, pytest (for the CUDA-only
#            tests) and the G1 files of example-robot-data as the package lays them out (the whole
#            wheel is 131 MB)
#   mjsite/, mjback/   with --with-mjlab: the mjlab peer (bench/peers/stage_mjlab.sh); --mjlab-only
#            packs just these (STAGE_PREFIX=m, say, beside a catwarp-only STAGE_PREFIX=c)
# Run ../shared/device/stage-wheels first (it fills .whl/1..3 with the big wheels).
# On the GPU machine, after copying every chunk of a set to /tmp/stage: bash bench/gpu_unpack.sh
# (-> /tmp/site with catwarp in it, /tmp/repo; or /tmp/mjsite and /tmp/mjback).
set -euo pipefail
cd "$(dirname "$0")/.."
erd=$(python3 -c "from catwarp.robots.urdf import robots_root; print(robots_root())")
prefix=${STAGE_PREFIX:-g}
tree=.whl/tree
mode=${1:-}
rm -rf "$tree" .whl/"$prefix"[0-9]* && mkdir -p "$tree/wheels" "$tree/out"
if [ "$mode" != "--mjlab-only" ]; then
  mkdir -p "$tree/out/site/cmeel.prefix/share/example-robot-data/robots"
  cat .whl/[0-9]/part-* | tar -x -C "$tree/wheels"
  rm -f "$tree/wheels"/mujoco_studio-*.whl  # only MuJoCo's own viewer needs it
  plat=(--python-version 3.12 --only-binary=:all: --platform manylinux_2_28_x86_64 --platform any)
  python3 -m pip download -q --no-deps "${plat[@]}" -d "$tree/wheels" \
    tyro==1.0.17 docstring-parser==0.18.0 typeguard==4.7.0 pytest==9.0.3 pluggy==1.7.0 iniconfig==2.3.1
  python3 -m pip install -q --no-index --no-deps --no-compile "${plat[@]}" --target "$tree/out/site" "$tree/wheels"/*.whl
  for robot in g1_description solo_description; do  # the registered tasks' robots (g1-flat, solo12-flat)
    cp -r "$erd/$robot" "$tree/out/site/cmeel.prefix/share/example-robot-data/robots/"
  done
  rm -rf "$tree/out/site/warp/tests" "$tree/out/site/warp/examples"  # Warp's own tests and examples: unused
fi
if [ "$mode" = "--with-mjlab" ] || [ "$mode" = "--mjlab-only" ]; then
  bash bench/peers/stage_mjlab.sh "$tree/out"
fi
tar -C "$tree/out" -cf - . | xz -T2 -6 > .whl/bundle.tar.xz
# as few equal chunks as fit beside the tracked work tree in one call (64 MiB, 1 MiB of margin) and
# what a lease's calls carry beside a chunk: .whl/pc (3 MB) with the first, a rough.pt to resume
# (9 MB at 4041 iterations; its history grows) with the second: STAGE_BESIDE_MIB, default 12
worktree=$(git ls-files -z | xargs -0 du -cb | tail -n 1 | cut -f1)
room=$((64 * 1024 * 1024 - worktree - (1 + ${STAGE_BESIDE_MIB:-12}) * 1024 * 1024))
size=$(stat -c %s .whl/bundle.tar.xz)
split -n $(((size + room - 1) / room)) -d -a 2 .whl/bundle.tar.xz .whl/part-
rm .whl/bundle.tar.xz
i=0
for f in .whl/part-*; do i=$((i+1)); mkdir -p ".whl/$prefix$i"; mv "$f" ".whl/$prefix$i/"; done
rm -rf "$tree"
du -sh .whl/"$prefix"*
