#!/bin/bash
# A/B on this CPU: box borders (terrain.py of the commit it ran on) against heightfield borders (the working tree's)
cd /work/main
cp catwarp/terrain.py /tmp/bd/terrain_new.py
git show HEAD:catwarp/terrain.py > /tmp/bd/terrain_old.py
measure() {  # state, index
  python -m catwarp.cli bench throughput --task g1-rough --nworld 64 --steps 40 --iterations 1 --device cpu --no-baseline --out /tmp/bd/ab/tp_$1_$2.json > /tmp/bd/ab/tp_$1_$2.txt 2>&1
  python -m catwarp.cli train g1-rough --env.nworld 4 --env.device cpu --ppo.horizon 4 --run.max-iterations 1 --run.log-dir /tmp/bd/ab --run.run-name run_$1_$2 --run.overwrite --run.no-console > /dev/null 2>&1
}
for s in old new; do cp /tmp/bd/terrain_$s.py catwarp/terrain.py; measure $s warm; done
for i in 1 2 3; do for s in old new; do cp /tmp/bd/terrain_$s.py catwarp/terrain.py; measure $s $i; done; done
cp /tmp/bd/terrain_new.py catwarp/terrain.py
echo ABDONE
