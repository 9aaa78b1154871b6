#!/usr/bin/env bash
# Warp's kernel cache and torch's compile cache (inductor's, Triton's inside it), taken from one GPU
# machine and laid on the next, so that a fresh machine skips the first compilation (63 s of Warp
# and 22 s of torch.compile on the H200 of 2026-12-16 09:03). Both are keyed by the source's hash
# and the card's architecture (sm_90 for H100 and H200 alike): a changed kernel recompiles only its
# own module.
#   bench/gpu_caches.sh env                  prints the exports that point the caches at /tmp/kcache
#   bench/gpu_caches.sh pack OUT_DIR         on the machine after a run: OUT_DIR/kcache.part-NN (<= 15 MB each)
#   bench/gpu_caches.sh unpack DIR           on a fresh machine, before the first run: DIR/kcache.part-*
# Here, keep the parts under .whl/kcache (git-ignored) and carry that folder beside a staging chunk.
set -euo pipefail
root=${KCACHE_ROOT:-/tmp/kcache}  # the tests point it elsewhere
case ${1:?env, pack or unpack} in
  env)
    echo "export WARP_CACHE_PATH=$root/warp TORCHINDUCTOR_CACHE_DIR=$root/inductor" ;;
  pack)
    out=${2:?output folder}
    mkdir -p "$out"
    rm -f "$out"/kcache.part-*
    tar -C "$(dirname "$root")" -c "$(basename "$root")" | xz -T0 -6 | split -b 15M -d - "$out/kcache.part-"
    ls -l "$out"/kcache.part-* ;;
  unpack)
    dir=${2:?folder of kcache.part-*}
    compgen -G "$dir/kcache.part-*" > /dev/null || { echo "gpu_caches: no kcache.part-* in $dir" >&2; exit 2; }
    mkdir -p "$(dirname "$root")"
    cat "$dir"/kcache.part-* | xz -d | tar -x -C "$(dirname "$root")"
    du -sh "$root" ;;
  *) echo "gpu_caches: unknown verb $1 (env, pack or unpack)" >&2; exit 2 ;;
esac
