#!/usr/bin/env bash
# One poll of bench/lease_job.sh: wait SECONDS (default 240), print the phases and the tail of every
# log, and bring back to $OUT the output folder (gout.tgz, without checkpoints and event files), the
# checkpoints of the rough, roughft, solo and box phases (rough.pt, roughft.pt, solo.pt, box.pt: the
# last resumes next lease), the solos phase's (solos.tgz, one per seed) and, once the job is done, the
# packed compile caches. compiled_here.txt lists the Warp binaries this machine compiled itself: on a
# prebuilt cache, what `catwarp prebuild` did not cover.
sleep "${1:-240}"
cat /tmp/gout/steps.txt 2>/dev/null
for f in /tmp/gout/*.txt; do echo "--- $f"; tail -n 3 "$f"; done
find /tmp/kcache/warp \( -name '*.cubin' -o -name '*.ptx' \) -newer /tmp/kcache/.marker -printf '%f\n' > /tmp/gout/compiled_here.txt 2>/dev/null
echo "Warp binaries compiled here: $(wc -l < /tmp/gout/compiled_here.txt)"
tar -C /tmp --exclude='*.pt' --exclude='events.out*' -czf "$OUT/gout.tgz" gout
for pair in g1_rough:rough g1_rough_ft:roughft solo12:solo g1_box:box; do
  ckpt=/tmp/gout/${pair%%:*}/run/model.pt
  [ -f "$ckpt" ] && cp "$ckpt" "$OUT/${pair##*:}.pt"
done
# the solos phase's checkpoints, one per seed, in one file (a poll brings back 8 files at most)
ckpts=$(cd /tmp/gout 2>/dev/null && compgen -G "solo12_seeds/runs/*/model.pt")
[ -n "$ckpts" ] && (cd /tmp/gout && tar -czf "$OUT/solos.tgz" $ckpts)
grep -q JOBDONE /tmp/gout/steps.txt 2>/dev/null && cp /tmp/kc/kcache.part-* "$OUT/" 2>/dev/null
ls -la "$OUT"
