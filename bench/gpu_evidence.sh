#!/usr/bin/env bash
# Issue 3's GPU evidence on a machine staged as bench/README.md says (catwarp's site folder on
# PYTHONPATH, mjlab's in $MJSITE and $MJBACK). Writes everything under OUT; runs the phases named
# (default: all, in this order), so that a phase can start while the next one's files still travel.
#   bench/gpu_evidence.sh OUT [tests] [throughput] [compile] [eager] [foreach] [bf16] [update] [peer] [train] [ttw] [walking] [soak] [levers] [coldstart] [startup] [solo] [solos] [rough] [ttwrough] [roughlevers] [suite] [roughcost] [box] [boxs] [ablation] [speed]
# NWORLD (default "4096 8192 1024 16384": the target sizes first, since the JSON grows row by row),
# VARIANT_NWORLD (the compile/eager/foreach/bf16/update phases' sizes, default "4096 8192"), STEPS, TRAIN_S, MJSITE,
# MJBACK override the defaults; PEER_JSON names the throughput JSON in OUT that the peer phase reuses
# for catwarp (default throughput.json; e.g. throughput_compile.json); THROUGHPUT_ARGS adds options
# to the throughput phase (e.g. "--no-baseline"), TRAIN_ARGS to the train phase (e.g. "--accel.bf16").
# ttw: bench/time_to_walk.py into OUT/ttw with TTW_SEEDS (default "0 1 2") and TTW_BUDGETS (default
# "30 60 90 120 180 240"), TTW_ARGS added (e.g. "--all-budgets --keep-checkpoints"); it resumes the table
# in OUT/ttw. walking: the throughput bench at VARIANT_NWORLD with the physics limit on the states of
# WALK_CKPT's policy (default OUT/ttw/runs/seed0_budget240/model.pt). soak: bench/soak.py into OUT/soak,
# SOAK_MIN minutes (default 25) of g1-flat at 4096 worlds, memory sampled every minute. levers:
# bench/levers.py into OUT/levers at LEVER_BUDGETS (default 120) x LEVER_SEEDS (default 0): a screen of
# the baseline and six levers on turning and speed, the actor's base velocity among them (confirm a
# winner over 3 seeds). coldstart:
# bench/cold_start.py into OUT/cold_start: fresh caches, --env.compile-workers 0 and 8, cold then warm,
# then on `catwarp prebuild`'s binaries (COLD_TASK, default g1-flat). startup: the same bench, one
# process of STARTUP_TASK (default g1-rough), --env.compile-workers STARTUP_WORKERS (default 0, catwarp
# train's default; several values run the processes below at each), on a copy of the lease's caches
# (/tmp/kcache: the binaries prebuilt on the CPU machine, before any phase filled them, and the
# packed caches a lease carries), into OUT/startup: a fresh GPU machine's
# start-up with prebuild's binaries, and the Warp modules they missed; three processes, with the
# compiler stack's imports prefetched, without, and with again (catwarp/prefetch.py), then one with
# only the loss and the GAE loop compiled (--accel.compile-parts loss gae) into OUT/startup_parts.
# solo: bench/train_eval.py on solo12-flat into OUT/solo12, SOLO_S seconds of training (default 240).
# rough: ROUGH_S seconds (default 600) of g1-rough training that doubles as the soak (memory sampled
# every minute), then the rough suite, into OUT/g1_rough (ROUGH_ARGS added); it resumes the checkpoint
# ROUGH_RESUME (default /tmp/stage/rough.pt) where one is, a run that a last lease began. roughft: ROUGHFT_S
# seconds (default 300) of g1-rough whose actor starts as the g1-flat walker of the tests (--run.init-actor,
# ROUGHFT_WARMUP critic-only iterations, default 20), then the rough suite, into OUT/g1_rough_ft. roughcost: g1-rough beside
# g1-flat in the throughput bench at VARIANT_NWORLD, then the terrain's regeneration time
# (bench/terrain_regen.py), then both again for g1-rough at each heightfield cell of ROUGHCOST_RES
# (default 0.05 m), then g1-rough with each broadphase of ROUGHCOST_BROADPHASE (default sap_tile), then
# with the G1's arm colliders (ROUGHCOST_ARMS, default 1), then with each contact and row pool of
# ROUGHCOST_POOL (NCONMAX:NJMAX pairs, default none).
# box: BOX_S seconds (default 1200) of g1-box training, then bench/box_eval.py's cases (success rate,
# sizes, a long transport, waypoints) into OUT/g1_box (BOX_ARGS added), then bench/box_terms.py on
# its policy into OUT/g1_box/terms (BOX_EVAL=0: the training only). boxs: the same for each seed of
# BOX_SEEDS (default "1 2", --env.seed added) into OUT/g1_box_seedS, one run a visible GPU at a time
# (all side by side on a host of as many cards, one after another on one).
# ttwrough: bench/time_to_walk.py on g1-rough into OUT/ttw_rough, RTTW_SEEDS (default "0") x RTTW_BUDGETS
# (default "150 300 600": the goal of 2.5 min and the target of 10), RTTW_ARGS added (to catwarp train,
# e.g. "--style.free-kinds stairs_up stairs_down slope": the seeds of a rough run), every run's
# policy kept (lease_poll.sh brings them back as ttw_rough.tgz). roughlevers: bench/levers.py on
# g1-rough into OUT/rough_levers, RLEVER_SEEDS (default "0") x RLEVER_BUDGETS (default 600), one
# variant per entry of RLEVERS ("NAME=OPTIONS" entries separated by ";", default
# "base=;sym01=--ppo.symmetry-coef 0.1"), RLEVER_COMMON added to every variant (the settings they
# share), every policy kept (lease_poll.sh: rough_levers.tgz). suite: `catwarp eval --suite` on each
# checkpoint of SUITE_CKPTS (paths or globs, expanded when the phase starts: a later phase's policies
# too, e.g. "/tmp/stage/ck/rough.pt $out/ttw_rough/runs/*/model.pt"), SUITE_ARGS added (e.g.
# "--suite-config.tile-trials 32": more trials a tile than the 8 of training's own suite), into
# OUT/suite/NAME.json (NAME: a model.pt's folder, VARIANT_folder for a levers screen's
# OUT/VARIANT/runs/RUN/model.pt, else the file's stem). ablation:
# bench/ablation.py into OUT/ablation, ABLATION_SEEDS (default "0") x every feature, ABLATION_S
# (default 600) s each; it resumes
# the study in OUT/ablation (carry ablation.json there from the last session). speed: the throughput
# bench at VARIANT_NWORLD on the working tree, then on an
# older commit's library (OLD_PACK, default /tmp/stage/old.tgz, made by bench/stage_old_tree.sh and
# laid out by bench/old_site.sh in OLD_SITE, default /tmp/site_old), same flags, same machine: OUT/throughput_new.json, throughput_old.json.
# OLD_ARGS is added to the old tree's bench: its own spelling of the working tree's defaults, e.g.
# OLD_ARGS="--ppo.compile on" for 9eb1968, whose default was eager (torch.compile became the CUDA
# default, as --accel.compile, after it).
# GPUS (default all): the ttw, solos, levers, ttwrough, roughlevers and ablation phases spread their fresh training
# processes over that many of the host's GPUs, one each at a time (their --gpus); on one GPU they
# run one after another. solos: Solo-12 over SOLO_SEEDS (default "0 1 2") at SOLO_S seconds each,
# with the suite (bench/time_to_walk.py --task solo12-flat, spread over GPUS) into OUT/solo12_seeds.
# Lanes: phases separated by " / " run as lanes side by side, lane i on the i-th visible GPU
# (CUDA_VISIBLE_DEVICES's entries, else every card nvidia-smi lists), each lane's phases one after
# another, e.g. `gpu_evidence.sh OUT rough / solo / roughcost tests`: a lane's sweeps stay on its card.
set -uo pipefail
out=${1:?output folder}
shift
phases=${*:-tests throughput compile eager foreach bf16 update peer train}
mkdir -p "$out"
gpus=${GPUS:-all}
: "${MJSITE:=/tmp/mjsite}" "${MJBACK:=/tmp/mjback}" "${TRAIN_S:=240}" "${STEPS:=100}"
step() { echo "== $(date +%T) $*" | tee -a "$out/steps.txt"; }
first_card() { local v=${CUDA_VISIBLE_DEVICES:-0}; echo "${v%%,*}"; }  # the tests phase's one card
for phase in $phases; do  # every name checked before anything runs
  case $phase in /|tests|throughput|compile|eager|foreach|bf16|update|peer|train|ttw|walking|soak|levers|coldstart|startup|solo|solos|rough|roughft|ttwrough|roughlevers|suite|roughcost|box|boxs|ablation|speed) ;; *) echo "gpu_evidence: unknown phase $phase" >&2; exit 2 ;; esac
done
run_phase() {
  case $1 in
    tests)  # the captured update and rollout against the eager ones, capturable Adam against stock Adam, terrain
      # regeneration and domain randomisation under a CUDA graph (the CUDA cases of these files; the CPU ones run too)
      CATWARP_REQUIRE_CUDA=1 CUDA_VISIBLE_DEVICES=$(first_card) python3 -m pytest -q -rfs -p no:cacheprovider tests/test_cuda_graphs.py tests/test_ppo.py \
        tests/test_randomize.py tests/test_terrain.py > "$out/gpu_tests.txt" 2>&1 ;;
    throughput)
      python3 -m catwarp.cli bench throughput --nworld ${NWORLD:-4096 8192 1024 16384} --steps "$STEPS" ${THROUGHPUT_ARGS:-} \
        --out "$out/throughput.json" > "$out/throughput.txt" 2>&1 ;;
    compile)  # torch.compile on (loss, GAE, Adam's step, the rollout's policy half-step): the CUDA default, at the target sizes
      python3 -m catwarp.cli bench throughput --nworld ${VARIANT_NWORLD:-4096 8192} --steps "$STEPS" --no-baseline --accel.compile on \
        --out "$out/throughput_compile.json" > "$out/throughput_compile.txt" 2>&1 ;;
    eager)  # torch.compile off (the default before 2026-12-15 15:30), fused Adam
      python3 -m catwarp.cli bench throughput --nworld ${VARIANT_NWORLD:-4096 8192} --steps "$STEPS" --no-baseline --accel.compile off \
        --out "$out/throughput_eager.json" > "$out/throughput_eager.txt" 2>&1 ;;
    foreach)  # eager (not compiled), with torch's foreach Adam instead of its fused kernel
      python3 -m catwarp.cli bench throughput --nworld ${VARIANT_NWORLD:-4096 8192} --steps "$STEPS" --no-baseline --accel.compile off --accel.no-fused-adam \
        --out "$out/throughput_foreach.json" > "$out/throughput_foreach.txt" 2>&1 ;;
    bf16)  # compiled, and the network passes of the update under bfloat16 autocast
      python3 -m catwarp.cli bench throughput --nworld ${VARIANT_NWORLD:-4096 8192} --steps "$STEPS" --no-baseline --accel.compile on \
        --accel.bf16 --out "$out/throughput_bf16.json" > "$out/throughput_bf16.txt" 2>&1 ;;
    update)  # the update alone on synthetic rollouts: each variant's ms, and its kernels by GPU time
      python3 bench/update_profile.py --nworld ${VARIANT_NWORLD:-4096 8192} --variants compile compile-unaligned eager eager-unaligned compile+bf16 \
        --out "$out/update_profile.json" > "$out/update_profile.txt" 2>&1 ;;
    peer)  # mjlab's files may still be on their way: wait for gpu_unpack.sh to finish them
      for _ in $(seq 600); do [ -f "$MJSITE/.complete" ] && break; sleep 1; done
      [ -f "$MJSITE/.complete" ] || { echo "gpu_evidence: no mjlab in $MJSITE after 10 min" | tee -a "$out/steps.txt" >&2; return 1; }
      local ours="$out/${PEER_JSON:-throughput.json}" reuse=()  # catwarp's run, if made in this call; else measured here
      [ -f "$ours" ] && reuse=(--catwarp-json "$ours")
      python3 bench/peers/compare.py --nworld 4096 8192 --mjlab-path "$MJSITE" --mjlab-fallback "$MJBACK" \
        "${reuse[@]}" --iterations 5 --out "$out/peer_mjlab.json" > "$out/peer.txt" 2>&1 ;;
    train)
      python3 bench/train_eval.py --nworld 4096 --max-time-s "$TRAIN_S" ${TRAIN_ARGS:-} --out "$out/train" > "$out/train.txt" 2>&1 ;;
    ttw)  # time to walk: fresh training processes per (seed, budget), the suite on each
      python3 bench/time_to_walk.py --seeds ${TTW_SEEDS:-0 1 2} --budgets ${TTW_BUDGETS:-30 60 90 120 180 240} ${TTW_ARGS:-} \
        --gpus "$gpus" --out "$out/ttw" >> "$out/ttw.txt" 2>&1 ;;
    walking)  # the physics limit on a walking policy's states, beside the other stages
      python3 -m catwarp.cli bench throughput --nworld ${VARIANT_NWORLD:-4096 8192} --steps "$STEPS" --no-baseline ${THROUGHPUT_ARGS:-} \
        --checkpoint "${WALK_CKPT:-$out/ttw/runs/seed0_budget240/model.pt}" --out "$out/throughput_walking.json" > "$out/throughput_walking.txt" 2>&1 ;;
    soak)  # one long run: device memory and host RSS every minute, throughput per minute
      python3 bench/soak.py --minutes "${SOAK_MIN:-25}" --nworld 4096 --out "$out/soak" > "$out/soak.txt" 2>&1 ;;
    levers)  # time to walk under the baseline and six levers, side by side (the symmetry loss at beta 0.1: at
      # 1.0 g1-rough collapsed on both seeds, bench/results/h100_20261225_0549)
      python3 bench/levers.py --budgets ${LEVER_BUDGETS:-120} --seeds ${LEVER_SEEDS:-0} --gpus "$gpus" --out "$out/levers" \
        --variant base= --variant "turns=--velocity.single-axis-fraction 0.3" --variant "noimu=--robot.no-imu" \
        --variant "linvel=--velocity.actor-lin-vel" \
        --variant "kl02=--ppo.desired-kl 0.02" --variant "sym=--ppo.symmetry-coef 0.1" \
        --variant "wide=--velocity.command-lo -0.5 -0.3 -0.8 --velocity.command-hi 1.0 0.3 0.8 --grid-lo -0.5 -0.3 -0.5 --grid-hi 1.0 0.3 0.5" \
        >> "$out/levers.txt" 2>&1 ;;
    solo)  # Solo-12 (solo12-flat): train under a wall-time budget, then the suite
      python3 bench/train_eval.py --task solo12-flat --nworld 4096 --max-time-s "${SOLO_S:-240}" --out "$out/solo12" > "$out/solo12.txt" 2>&1 ;;
    solos)  # Solo-12 over seeds, side by side where there are several GPUs: each seed's suite at SOLO_S
      python3 bench/time_to_walk.py --task solo12-flat --seeds ${SOLO_SEEDS:-0 1 2} --budgets "${SOLO_S:-240}" \
        --all-budgets --keep-checkpoints --gpus "$gpus" --out "$out/solo12_seeds" >> "$out/solo12_seeds.txt" 2>&1 ;;
    rough)  # rough terrain: a training run sampled as a soak, then its suite; a checkpoint every 25
      # iterations (lease_poll.sh brings it back as rough.pt), resumed from ROUGH_RESUME when a last lease left one
      local resume=() from=${ROUGH_RESUME:-/tmp/stage/rough.pt}
      [ -f "$from" ] && resume=(--run.resume "$from")
      python3 bench/train_eval.py --task g1-rough --nworld 4096 --max-time-s "${ROUGH_S:-600}" --sample-memory-s 60 \
        --run.save-interval 25 "${resume[@]}" ${ROUGH_ARGS:-} --out "$out/g1_rough" > "$out/g1_rough.txt" 2>&1 ;;
    roughft)  # g1-rough from the kept g1-flat walker's actor (docs/training.md), then the rough suite
      python3 bench/train_eval.py --task g1-rough --nworld 4096 --max-time-s "${ROUGHFT_S:-300}" --run.save-interval 25 \
        --run.init-actor tests/data/g1_flat_walking --ppo.critic-warmup-iterations "${ROUGHFT_WARMUP:-20}" \
        ${ROUGHFT_ARGS:-} --out "$out/g1_rough_ft" > "$out/g1_rough_ft.txt" 2>&1 ;;
    box)  # box transport: box_run into OUT/g1_box
      box_run "$out/g1_box" ;;
    boxs)  # box transport over seeds, side by side on the visible GPUs (one run a card, in waves)
      local cards seeds pids=() i=0 rc=0 s p card
      mapfile -t cards < <(visible_cards)
      [ ${#cards[@]} -gt 0 ] || cards=("")  # no nvidia-smi (the tests): one run at a time, no card named
      read -r -a seeds <<< "${BOX_SEEDS:-1 2}"
      for s in "${seeds[@]}"; do
        card=${cards[$((i % ${#cards[@]}))]}
        ([ -z "$card" ] || export CUDA_VISIBLE_DEVICES=$card; box_run "$out/g1_box_seed$s" --env.seed "$s") &
        pids+=($!)
        i=$((i + 1))
        if [ ${#pids[@]} -eq ${#cards[@]} ]; then
          for p in "${pids[@]}"; do wait "$p" || rc=1; done
          pids=()
        fi
      done
      for p in "${pids[@]}"; do wait "$p" || rc=1; done
      return $rc ;;
    ttwrough)  # time to walk on rough terrain: fresh g1-rough processes per budget, the terrain suite on each
      python3 bench/time_to_walk.py --task g1-rough --seeds ${RTTW_SEEDS:-0} --budgets ${RTTW_BUDGETS:-150 300 600} \
        --gpus "$gpus" --keep-checkpoints --out "$out/ttw_rough" ${RTTW_ARGS:-} >> "$out/ttw_rough.txt" 2>&1 ;;
    roughlevers)  # rough-terrain levers, one after another on one GPU: fresh runs, the suite on each, policies kept
      local spec specs=() variants=()
      IFS=';' read -ra specs <<< "${RLEVERS:-base=;sym01=--ppo.symmetry-coef 0.1}"
      for spec in "${specs[@]}"; do
        spec="${spec#"${spec%%[![:space:]]*}"}"  # the entry without its leading blanks
        [ -n "$spec" ] && variants+=(--variant "$spec ${RLEVER_COMMON:-}")
      done
      python3 bench/levers.py --task g1-rough --keep-checkpoints --budgets ${RLEVER_BUDGETS:-600} --seeds ${RLEVER_SEEDS:-0} \
        --gpus "$gpus" --out "$out/rough_levers" "${variants[@]}" >> "$out/rough_levers.txt" 2>&1 ;;
    suite)  # the evaluation suite on given checkpoints (one catwarp eval each), e.g. at more trials a tile
      mkdir -p "$out/suite"
      local ck name variant rc=0 n=0
      for ck in ${SUITE_CKPTS:?SUITE_CKPTS: the checkpoints to evaluate}; do
        [ -f "$ck" ] || { echo "gpu_evidence: suite: no checkpoint $ck" >> "$out/suite.txt"; rc=1; continue; }
        name=$(basename "$ck" .pt)
        if [ "$name" = model ]; then  # RUN of .../runs/RUN/model.pt; a levers screen's VARIANT_RUN
          name=$(basename "$(dirname "$ck")")
          variant=$(dirname "$(dirname "$(dirname "$ck")")")
          [ -f "$(dirname "$variant")/levers.json" ] && name="$(basename "$variant")_$name"
        fi
        python3 -m catwarp.cli eval --checkpoint "$ck" --suite ${SUITE_ARGS:-} --output "$out/suite/$name.json" \
          >> "$out/suite.txt" 2>&1 || rc=1
        n=$((n + 1))
      done
      [ "$n" -gt 0 ] || rc=1
      return $rc ;;
    ablation)  # the paper's six learning features, each alone against the baseline (Sec. IV-E, V)
      python3 bench/ablation.py --seeds ${ABLATION_SEEDS:-0} --budget-s "${ABLATION_S:-600}" --gpus "$gpus" \
        --out "$out/ablation" >> "$out/ablation.txt" 2>&1 ;;
    roughcost)  # rough terrain's cost beside flat ground in one call, and the terrain's regeneration
      for task in g1-rough g1-flat; do
        python3 -m catwarp.cli bench throughput --task "$task" --nworld ${VARIANT_NWORLD:-4096 8192} --steps "$STEPS" --no-baseline \
          --out "$out/throughput_$task.json" > "$out/throughput_$task.txt" 2>&1 || return 1
      done
      python3 bench/terrain_regen.py --out "$out/terrain_regen.json" > "$out/terrain_regen.txt" 2>&1 || return 1
      # the stairs' lever: half the heightfield cell (a riser a 0.05 m ramp, not 0.1 m), its cost in
      # training and in regeneration (ROUGHCOST_RES, default 0.05; empty skips it)
      for res in ${ROUGHCOST_RES-0.05}; do
        python3 -m catwarp.cli bench throughput --task g1-rough --task-options="--terrain.resolution $res" \
          --nworld ${VARIANT_NWORLD:-4096 8192} --steps "$STEPS" --no-baseline --out "$out/throughput_g1-rough_res$res.json" \
          > "$out/throughput_g1-rough_res$res.txt" 2>&1 || return 1
        python3 bench/terrain_regen.py --resolution "$res" --out "$out/terrain_regen_res$res.json" \
          > "$out/terrain_regen_res$res.txt" 2>&1 || return 1
      done
      # the broadphase's lever: sort the geoms' extents rather than test g1-rough's 2,902 candidate
      # pairs a world (ROUGHCOST_BROADPHASE, default sap_tile; empty skips it)
      for bp in ${ROUGHCOST_BROADPHASE-sap_tile}; do
        python3 -m catwarp.cli bench throughput --task g1-rough --broadphase "$bp" --nworld ${VARIANT_NWORLD:-4096 8192} \
          --steps "$STEPS" --no-baseline --out "$out/throughput_g1-rough_$bp.json" > "$out/throughput_g1-rough_$bp.txt" 2>&1 || return 1
      done
      # the arms' lever: the G1 with its arm colliders, which g1-rough leaves out (its pool then grows
      # from 32 to 48 contacts a world): what leaving them out saves (ROUGHCOST_ARMS=0 skips it)
      if [ "${ROUGHCOST_ARMS:-1}" = 1 ]; then
        python3 -m catwarp.cli bench throughput --task g1-rough --task-options="--robot.arm-contacts" \
          --nworld ${VARIANT_NWORLD:-4096 8192} --steps "$STEPS" --no-baseline --out "$out/throughput_g1-rough_arms.json" \
          > "$out/throughput_g1-rough_arms.txt" 2>&1 || return 1
      fi
      # the pool's lever: MuJoCo-Warp's solver runs a thread for every constraint row of every world,
      # used or not; g1-rough allocates 32 contacts and 128 rows a world (ROUGHCOST_POOL, NCONMAX:NJMAX
      # pairs, e.g. 48:128; empty, the default, skips it)
      for pool in ${ROUGHCOST_POOL-}; do
        python3 -m catwarp.cli bench throughput --task g1-rough --nconmax "${pool%%:*}" --njmax "${pool##*:}" \
          --nworld ${VARIANT_NWORLD:-4096 8192} --steps "$STEPS" --no-baseline --out "$out/throughput_g1-rough_pool${pool/:/_}.json" \
          > "$out/throughput_g1-rough_pool${pool/:/_}.txt" 2>&1 || return 1
      done ;;
    speed)  # the working tree beside an older commit, one after the other on this machine
      bash bench/old_site.sh "${OLD_PACK:-/tmp/stage/old.tgz}" "${OLD_SITE:-/tmp/site_old}" > "$out/old_site.txt" 2>&1 || return 1
      python3 -m catwarp.cli bench throughput --nworld ${VARIANT_NWORLD:-4096 8192} --steps "$STEPS" --no-baseline \
        --out "$out/throughput_new.json" > "$out/throughput_new.txt" 2>&1 || return 1
      (cd /tmp && PYTHONPATH="${OLD_SITE:-/tmp/site_old}" python3 -m catwarp.cli bench throughput --nworld ${VARIANT_NWORLD:-4096 8192} \
        --steps "$STEPS" --no-baseline ${OLD_ARGS:-} --out "$out/throughput_old.json") > "$out/throughput_old.txt" 2>&1 ;;
    coldstart)  # a first run on a fresh machine, with and without the parallel module compilation, and on
      # the Warp binaries `catwarp prebuild` compiled on this machine's CPU (COLD_TASK, default g1-flat)
      python3 bench/cold_start.py --task "${COLD_TASK:-g1-flat}" --workers 0 8 --prebuilt --out "$out/cold_start" \
        > "$out/cold_start.txt" 2>&1 ;;
    startup)  # a fresh machine's start-up on the binaries prebuilt elsewhere (STARTUP_TASK, default g1-rough)
      python3 bench/cold_start.py --task "${STARTUP_TASK:-g1-rough}" --workers ${STARTUP_WORKERS:-0} --prefetch 1 0 1 --caches "${KCACHE_ROOT:-/tmp/kcache}" \
        --out "$out/startup" > "$out/startup.txt" 2>&1 &&
      python3 bench/cold_start.py --task "${STARTUP_TASK:-g1-rough}" --workers ${STARTUP_WORKERS:-0} --caches "${KCACHE_ROOT:-/tmp/kcache}" \
        --out "$out/startup_parts" --accel.compile-parts loss gae > "$out/startup_parts.txt" 2>&1 ;;
  esac
}
box_run() {  # DIR [ARGS]: a g1-box training run into DIR (BOX_S seconds, BOX_ARGS and ARGS added), its
  # evaluation (250 nominal trials, 64 per other case), then Table III's terms by the distance to the
  # target for the policy it left (bench/box_terms.py, 256 trials); BOX_EVAL=0 trains only (a short
  # lease's device time goes to training; both run on model.pt elsewhere). The log is DIR.txt.
  local dir=$1 noeval=()
  shift
  [ "${BOX_EVAL:-1}" = 0 ] && noeval=(--no-eval)
  # shellcheck disable=SC2086  # BOX_ARGS is words
  python3 bench/train_eval.py --task g1-box --nworld 4096 --max-time-s "${BOX_S:-1200}" --suite-trials 64 \
    "${noeval[@]}" ${BOX_ARGS:-} "$@" --out "$dir" > "$dir.txt" 2>&1 || return 1
  [ "${BOX_EVAL:-1}" = 0 ] && return 0
  python3 bench/box_terms.py --checkpoint "$dir/run/model.pt" --trials 256 --out "$dir/terms" \
    >> "$dir.txt" 2>&1 || echo "box_terms failed; the training and its evaluation stand" >> "$dir.txt"
}
visible_cards() {  # the GPUs this lane may use, one index a line: CUDA_VISIBLE_DEVICES's, else nvidia-smi's
  if [ -n "${CUDA_VISIBLE_DEVICES:-}" ]; then
    tr ',' '\n' <<< "${CUDA_VISIBLE_DEVICES// /}"
  else
    nvidia-smi --query-gpu=index --format=csv,noheader 2>/dev/null
  fi
}
run_lane() {  # the phases given, one after another; the failed ones appended to $out/failed.txt
  local phase rc tag=${lane_tag:-}
  for phase in "$@"; do
    step "$phase$tag"
    run_phase "$phase"
    rc=$?
    step "$phase rc=$rc$tag"
    [ "$rc" -eq 0 ] || echo "$phase" >> "$out/failed.txt"
  done
}
rm -f "$out/failed.txt"
if [[ " $phases " == *" / "* ]]; then
  mapfile -t cards < <(visible_cards)
  IFS=/ read -r -a lanes <<< "$phases"
  if [ ${#lanes[@]} -gt ${#cards[@]} ]; then
    echo "gpu_evidence: ${#lanes[@]} lanes but ${#cards[@]} GPU(s) visible (${cards[*]:-none})" >&2
    exit 2
  fi
  pids=()
  for i in "${!lanes[@]}"; do
    # shellcheck disable=SC2086  # a lane's phases are words
    (export CUDA_VISIBLE_DEVICES=${cards[$i]// /}; lane_tag=" [lane $i, GPU ${cards[$i]// /}]"; run_lane ${lanes[$i]}) &
    pids+=($!)
  done
  wait "${pids[@]}"
else
  # shellcheck disable=SC2086
  run_lane $phases
fi
failed=$(paste -sd' ' "$out/failed.txt" 2>/dev/null)
step "done: $phases; failed: ${failed:-none}"
[ -z "$failed" ]
