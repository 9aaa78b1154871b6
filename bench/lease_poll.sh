#!/usr/bin/env bash
# One poll of bench/lease_job.sh: wait SECONDS (default 240), print the phases and the tail of every
# log, and bring back to $OUT the output folder (gout.tgz, without checkpoints and event files), the
# checkpoints of the rough, roughft, solo, box and boxs phases (rough.pt, roughft.pt, solo.pt, box.pt,
# box_seedS.pt: the last resume next lease), the solos phase's (solos.tgz, one per seed), the
# ttwrough phase's (ttw_rough.tgz, one per seed and budget: for CPU checks of its policies), the
# roughlevers phase's (rough_levers.tgz) and, once
# the job is done, the packed compile caches. compiled_here.txt lists the Warp binaries this machine
# compiled itself: on a prebuilt cache, what `catwarp prebuild` did not cover. When the phases are
# done but the caches are not packed yet (steps.txt has `done:` and no JOBDONE), it waits up to
# JOBDONE_WAIT seconds more (default 60: give the poll's `run` call SECONDS + 60 s); only the steps of
# the latest lease_job.sh start count for that. GOUT (default
# /tmp/gout) and KC (default /tmp/kc, the packed caches) are for the tests.
gout=${GOUT:-/tmp/gout} kc=${KC:-/tmp/kc}
# the steps since the latest lease_job.sh start (its "job:" line): a second start after JOBDONE
# appends to the same steps.txt, and the first job's `done:` and JOBDONE are not the second's
latest() { awk '/^== [0-9:]+ job: /{s = ""} {s = s $0 "\n"} END {printf "%s", s}' "$gout/steps.txt" 2>/dev/null; }
sleep "${1:-240}"
if latest | grep -q "done:"; then
  for _ in $(seq "${JOBDONE_WAIT:-60}"); do latest | grep -q JOBDONE && break; sleep 1; done
fi
cat "$gout/steps.txt" 2>/dev/null
for f in "$gout"/*.txt; do echo "--- $f"; tail -n 3 "$f"; done
find /tmp/kcache/warp \( -name '*.cubin' -o -name '*.ptx' \) -newer /tmp/kcache/.marker -printf '%f\n' > "$gout/compiled_here.txt" 2>/dev/null
echo "Warp binaries compiled here: $(wc -l < "$gout/compiled_here.txt")"
tar -C "$(dirname "$gout")" --exclude='*.pt' --exclude='events.out*' -czf "$OUT/gout.tgz" "$(basename "$gout")"
for pair in g1_rough:rough g1_rough_ft:roughft solo12:solo g1_box:box; do
  ckpt=$gout/${pair%%:*}/run/model.pt
  [ -f "$ckpt" ] && cp "$ckpt" "$OUT/${pair##*:}.pt"
done
# the boxs phase's checkpoints, one per seed (box_seedS.pt)
for ckpt in "$gout"/g1_box_seed*/run/model.pt; do
  [ -f "$ckpt" ] || continue
  seed=${ckpt#"$gout"/g1_box_seed}
  cp "$ckpt" "$OUT/box_seed${seed%%/*}.pt"
done
# the solos phase's checkpoints, one per seed, in one file (a poll brings back 8 files at most)
ckpts=$(cd "$gout" 2>/dev/null && compgen -G "solo12_seeds/runs/*/model.pt")
[ -n "$ckpts" ] && (cd "$gout" && tar -czf "$OUT/solos.tgz" $ckpts)
ckpts=$(cd "$gout" 2>/dev/null && compgen -G "ttw_rough/runs/*/model.pt")
[ -n "$ckpts" ] && (cd "$gout" && tar -czf "$OUT/ttw_rough.tgz" $ckpts)
# the roughlevers phase's (rough_levers.tgz: one per variant, seed and budget)
ckpts=$(cd "$gout" 2>/dev/null && compgen -G "rough_levers/*/runs/*/model.pt")
[ -n "$ckpts" ] && (cd "$gout" && tar -czf "$OUT/rough_levers.tgz" $ckpts)
latest | grep -q JOBDONE && cp "$kc"/kcache.part-* "$OUT/" 2>/dev/null
ls -la "$OUT"
