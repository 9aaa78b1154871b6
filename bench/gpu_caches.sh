#!/usr/bin/env bash
# Warp's kernel cache and torch's compile cache (inductor's, Triton's inside it), taken from one GPU
# machine and laid on the next, so that a fresh machine skips the first compilation (63 s of Warp
# and 22 s of torch.compile on the H200 of 2026-12-16 09:03). Both are keyed by the source's hash
# and the card's architecture (sm_90 for H100 and H200 alike): a changed kernel recompiles only its
# own module.
#   bench/gpu_caches.sh env                  prints the exports that point the caches at /tmp/kcache
#   bench/gpu_caches.sh pack OUT_DIR         on the machine after a run: OUT_DIR/kcache.part-NN (<= 15 MB each)
#   bench/gpu_caches.sh unpack DIR           on a fresh machine, before the first run: DIR/kcache.part-*
#   bench/gpu_caches.sh prebuild OUT_DIR TASK...   here, without a GPU: `catwarp prebuild` of each task
#                                            for sm_90, its CUDA binaries packed as OUT_DIR/kcache.part-*
#                                            (unpack them there as above); the parts already in OUT_DIR
#                                            seed it, so only changed modules compile, and modules no
#                                            task of the list uses are dropped
#   bench/gpu_caches.sh check DIR TASK...    here, before a lease: exit 1, naming them, when the parts in
#                                            DIR lack a binary of a task (built before a kernel changed);
#                                            writes DIR/source, the commit of this tree (+dirty)
# Here, keep the parts under .whl/kcache (git-ignored) and carry that folder beside a staging chunk.
set -euo pipefail
root=${KCACHE_ROOT:-/tmp/kcache}  # the tests point it elsewhere
case ${1:?env, pack, unpack, prebuild or check} in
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
    # into $root whatever the packing machine's root was named (a prebuild under KCACHE_ROOT=/tmp/kc2
    # once laid its 105 binaries in /tmp/kc2, where no run looked: the lease of 2026-12-21 21:06)
    mkdir -p "$root"
    cat "$dir"/kcache.part-* | xz -d | tar -x -C "$root" --strip-components=1
    du -sh "$root" ;;
  prebuild)
    out=${2:?output folder}
    shift 2
    [ $# -gt 0 ] || { echo "gpu_caches: prebuild needs at least one task" >&2; exit 2; }
    work=$(mktemp -d)
    name=$(basename "$root")  # laid out as pack lays it, so that unpack puts it under $root
    if compgen -G "$out/kcache.part-*" > /dev/null; then  # the last build: its unchanged modules are kept
      mkdir -p "$work/$name" && cat "$out"/kcache.part-* | xz -d | tar -x -C "$work/$name" --strip-components=1
    fi
    for task in "$@"; do
      python3 -m catwarp.cli prebuild --arch 90 --out "$work/$name/warp" "$task" || exit 1
    done
    python3 - "$work/$name/warp" "$@" <<'PY'
import json, pathlib, shutil, sys  # keep the modules (and manifest entries) of the tasks just built
for cache in pathlib.Path(sys.argv[1]).iterdir():
  manifest = json.loads((cache / "prebuild.json").read_text()) if (cache / "prebuild.json").is_file() else {}
  manifest = {t: e for t, e in manifest.items() if t in sys.argv[2:]}
  keep = {m for e in manifest.values() for m in e["modules"]}
  dropped = [d for d in cache.iterdir() if d.is_dir() and d.name not in keep]
  for d in dropped:
    shutil.rmtree(d)
  if manifest:
    (cache / "prebuild.json").write_text(json.dumps(manifest, indent=1))
  else:
    shutil.rmtree(cache)  # another Warp version's binaries
  print(f"gpu_caches: {cache.name}: {len(keep)} modules kept, {len(dropped)} dropped")
PY
    mkdir -p "$out"
    rm -f "$out"/kcache.part-*
    tar -C "$work" -c "$name" | xz -T0 -6 | split -b 15M -d - "$out/kcache.part-"
    rm -rf "$work"
    ls -l "$out"/kcache.part-* ;;
  check)
    dir=${2:?folder of kcache.part-*}
    shift 2
    [ $# -gt 0 ] || { echo "gpu_caches: check needs at least one task" >&2; exit 2; }
    compgen -G "$dir/kcache.part-*" > /dev/null || { echo "gpu_caches: no kcache.part-* in $dir" >&2; exit 2; }
    work=$(mktemp -d)
    cat "$dir"/kcache.part-* | xz -d | tar -x -C "$work"
    rc=0
    for task in "$@"; do
      python3 -m catwarp.cli prebuild --arch 90 --check --out "$(echo "$work"/*/warp)" "$task" | tail -n 1 || rc=1
    done
    rm -rf "$work"
    # the commit this tree is (catwarp/provenance.py): the GPU machine's copy has no .git, and
    # bench/lease_job.sh exports it from the parts' folder as CATWARP_SOURCE
    here="$(dirname "$0")/.."
    if commit=$(git -C "$here" rev-parse HEAD 2>/dev/null); then
      git -C "$here" diff --quiet HEAD 2>/dev/null || commit="$commit+dirty"
      echo "$commit" > "$dir/source"
    fi
    exit $rc ;;
  *) echo "gpu_caches: unknown verb $1 (env, pack, unpack, prebuild or check)" >&2; exit 2 ;;
esac
