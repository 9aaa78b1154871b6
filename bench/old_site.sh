#!/usr/bin/env bash
# On the GPU machine: /tmp/site_old = /tmp/site (gpu_unpack.sh's packages) with catwarp replaced by the
# library packed by bench/stage_old_tree.sh (laid out as pip would: catwarp.kernels from kernels/, ...).
#   bash bench/old_site.sh .whl/old/REV.tgz [/tmp/site_old]
set -euo pipefail
pack=${1:?REV.tgz from bench/stage_old_tree.sh}
dest=${2:-/tmp/site_old}
src=$(mktemp -d)
tar -xzf "$pack" -C "$src"
rm -rf "$dest" && mkdir -p "$dest"
for entry in /tmp/site/*; do  # every package but catwarp, linked rather than copied
  [ "$(basename "$entry")" = catwarp ] || ln -s "$entry" "$dest/"
done
cp -r "$src/catwarp" "$dest/catwarp"
for d in kernels robots tasks; do cp -r "$src/$d" "$dest/catwarp/$d"; done
echo "old catwarp in $dest"
