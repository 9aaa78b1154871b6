#!/usr/bin/env bash
# The one background job of a GPU lease, on a machine staged as bench/README.md says ("A lease, step
# by step"): lays down the Warp binaries that `bench/gpu_caches.sh prebuild` built without a GPU (when
# they came in /tmp/stage/pc) and the last lease's packed caches (/tmp/stage/kc), runs
# bench/gpu_evidence.sh's PHASES (default: rough solo roughcost tests) into /tmp/gout, then packs the
# compile caches. Start it from /tmp/repo under setsid:
#   PHASES="rough" ROUGH_S=600 setsid nohup bash bench/lease_job.sh > /tmp/job.log 2>&1 &
# On several GPUs, " / " in PHASES separates lanes that run side by side, one card each
# (bench/gpu_evidence.sh), e.g. PHASES="rough / solos / ttwrough / roughcost tests".
cd /tmp/repo && export PYTHONPATH=/tmp/site
# started under setsid, the job leads its own process group: bench/lease_stop.sh stops it by that id
[ "$(cut -d' ' -f5 /proc/$$/stat)" = "$$" ] && echo $$ > "${JOB_PID:-/tmp/job.pid}"
# The image sets PYTHONDONTWRITEBYTECODE and its torch ships no __pycache__, and gpu_unpack.sh installs
# with --no-compile: every process compiled torch, torch._dynamo, torch._inductor and mujoco_warp from
# source (H100, 2026-12-23: 17.0 s of imports, 7.0 s once the bytecode is kept). Keep it under
# /tmp/pycache, and fill it beside the first phase (py_compile writes each file atomically).
unset PYTHONDONTWRITEBYTECODE
export PYTHONPYCACHEPREFIX=/tmp/pycache
torch_dir=$(python3 -c "import importlib.util as u; print(u.find_spec('torch').submodule_search_locations[0])")
nohup python3 -m compileall -q -j 0 -x '/tests?/' "$torch_dir" /tmp/site > /tmp/compileall.log 2>&1 &
# the commit this copy was made from (bench/gpu_caches.sh check wrote it beside the parts): every
# JSON and checkpoint of the job records it (catwarp/provenance.py)
[ -f /tmp/stage/pc/source ] && export CATWARP_SOURCE="$(cat /tmp/stage/pc/source)"
eval "$(bash bench/gpu_caches.sh env)"
mkdir -p /tmp/gout
# a second start after JOBDONE appends to the same steps.txt: lease_poll.sh reads what follows this line
echo "== $(date +%T) job: ${PHASES:-rough solo roughcost tests}" >> /tmp/gout/steps.txt
if compgen -G "/tmp/stage/pc/kcache.part-*" > /dev/null; then
  bash bench/gpu_caches.sh unpack /tmp/stage/pc > /tmp/gout/prebuilt.txt 2>&1
  echo "CUDA binaries laid down: $(find /tmp/kcache/warp \( -name '*.cubin' -o -name '*.ptx' \) | wc -l)" >> /tmp/gout/prebuilt.txt
fi
# the caches the last lease's machine packed (lease_poll.sh's kcache.part-*, kept in .whl/kcache and
# carried to /tmp/stage/kc): its Warp binaries and torch.compile's, which no CPU can prebuild
if compgen -G "/tmp/stage/kc/kcache.part-*" > /dev/null; then
  bash bench/gpu_caches.sh unpack /tmp/stage/kc >> /tmp/gout/prebuilt.txt 2>&1
  echo "with the last lease's caches: $(find /tmp/kcache/inductor -type f 2>/dev/null | wc -l) torch.compile files" >> /tmp/gout/prebuilt.txt
fi
mkdir -p /tmp/kcache && touch /tmp/kcache/.marker  # lease_poll.sh lists the binaries compiled after it
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > /tmp/gout/gpu.txt 2>&1
bash bench/gpu_evidence.sh /tmp/gout ${PHASES:-rough solo roughcost tests}
bash bench/gpu_caches.sh pack /tmp/kc > /tmp/gout/kcache.txt 2>&1
echo JOBDONE >> /tmp/gout/steps.txt
