#!/usr/bin/env bash
# Blocked HalfCheetah, sigma 0.1, the seven ICRL methods, 4 seeds, the full preset budget, one method
# after the other, on one GPU machine across several device commands: `start` picks how MJX's solver
# loops (envs.mjx_solver: while, scan, unrolled) and XLA's flags (the default, or loops as CUDA
# graphs) by a probe of the 40-env step (a sampling chain's batch), launches the grid in its own
# process session (it outlives the command while the machine stays warm) and waits; `wait` waits
# again. Both return before SECONDS and leave the small outputs (results, metrics, timing, logs,
# probes; no checkpoints) in OUT_DIR/grid.tar.gz, the expert files beside it.
# With EXPERTS="TASK ...", `start` first makes those tasks' expert files with make_experts.sh
# (PPO-Lag preset, 4 seeds, best seed, feasible episodes only; files, runs and logs in the tar's
# experts/); REMAKE_EXPERT=1 adds blocked-halfcheetah, and the grid then learns from the remade file
# rather than experts/blocked-halfcheetah-0.1.npz. An expert training still running or stopped short
# (Ant's takes about 28 minutes) comes back with its checkpoints
# in OUT_DIR/expert_runs.tar.gz; with CARRIED=FILE (that tar, carried in the repository to a later
# machine) `start` puts the runs back first, and make_experts.sh resumes them.
# With MAX_SECONDS=S, each method stops cleanly after the first chunk that ends past S seconds and is
# evaluated there (results.json says `stopped_early` and how many iterations ran): set it below the
# time the machine stays available, so that a run cut short still has its evaluation.
# The probe times each pairing and keeps the one with the least 120 x (ms per step) + 4 x (compile s): a
# UAICRL iteration is about 2,400 sequential env steps, mostly of small batches (50 iterations: 120,000
# steps), and its program compiles about four env steps (sampling, generation, forward, evaluation).
# With PROBE=0, `start` skips the five probes (their compiles alone took 143 s on an H100) and runs
# SOLVER_LOOP (default scan, which the probe of 2026-12-16 chose there: docs/benchmarks.md) with
# XLA's defaults.
# With IMPL=warp the grid steps MuJoCo Warp's kernels (env.impl; warp-lang must be importable).
# SIGTERM to a method's process (`pkill -TERM -f "experiments[.]mujoco_grid run"`) stops it after its chunk in flight, evaluated.
# usage: [EXPERTS="TASK ..." [CARRIED=FILE]] [REMAKE_EXPERT=1] [MAX_SECONDS=S] [PROBE=0 [SOLVER_LOOP=L]] [IMPL=I] experiments/hc_grid_gpu.sh start|wait OUT_DIR SECONDS [METHOD ...]
set -u
mode=${1:?usage: experiments/hc_grid_gpu.sh start|wait OUT_DIR SECONDS [METHOD ...]}
out=${2:?OUT_DIR}
deadline=$(( $(date +%s) + ${3:?SECONDS} ))
shift 3
methods=${*:-uaicrl uaicrl-nda icrl vicrl gacl bc2l uaicrl-nrs}  # NDA second: FTG generates near-random episodes
work=/tmp/hc_grid  # on the GPU machine; lives as long as the machine stays warm
source "$(dirname "$0")/gpu_common.sh"
mkdir -p "$out" "$work"
export JAX_COMPILATION_CACHE_DIR=$work/jax_cache  # a resumed or retried cell compiles nothing again

probe_score() {  # SOLVER_LOOP FLAGS_NAME: "<score> <ms/step> <compile s>" of the 40-env step, or nothing
  local flags=""; [ "$2" = graphs ] && flags=$GRAPHS_FLAGS
  step_probe 40 "$flags" "$work/probe_$1_$2.json" "$1" |
    awk '{ printf "%.0f %s %s\n", 120 * $2 + 4 * $3, $2, $3 }'
}

if [ "$mode" = start ]; then
  print_versions | tee "$work/gpu.txt"
  flags="" loop=${SOLVER_LOOP:-scan} best=""
  if [ "${PROBE:-1}" = 0 ]; then
    echo "step probes skipped (PROBE=0)" | tee -a "$work/gpu.txt"
  else
    echo "40 envs: solver loop, XLA flags, score, ms per step, compile s" | tee -a "$work/gpu.txt"
    for pairing in "while default" "scan default" "unrolled default" "scan graphs" "unrolled graphs"; do
      result=$(probe_score $pairing)
      echo "$pairing ${result:-failed}" | tee -a "$work/gpu.txt"
      score=${result%% *}
      if [ -n "$result" ] && { [ -z "$best" ] || [ "$score" -lt "$best" ]; }; then
        best=$score loop=${pairing% *} flags=""
        [ "${pairing#* }" = graphs ] && flags=$GRAPHS_FLAGS
      fi
    done
  fi
  echo "solver_loop=$loop XLA_FLAGS=$flags" | tee -a "$work/gpu.txt"
  mkdir -p "$work/experts"
  [ -n "${CARRIED:-}" ] && tar xzf "$CARRIED" -C "$work/experts" && echo "resuming $(ls "$work/experts")" | tee -a "$work/gpu.txt"
  expert=experts/blocked-halfcheetah-0.1.npz expert_tasks=${EXPERTS:-}
  [ "${REMAKE_EXPERT:-0}" = 1 ] && expert_tasks="blocked-halfcheetah $expert_tasks"
  cat > "$work/grid.sh" <<INNER
cd $PWD
grid() {  # XLA_FLAGS SOLVER_LOOP METHOD: the HalfCheetah cell of METHOD (resumed if it has a checkpoint)
  XLA_FLAGS="\$1" python3 -m experiments.mujoco_grid run --experts $work/experts --out $work/grid \
    --tasks blocked-halfcheetah --noises 0.1 --methods \$3 --set loop.max_seconds=${MAX_SECONDS:-0} \
    --set env.solver_loop=\$2 --set env.impl=${IMPL:-jax}
}
for task in $expert_tasks; do
  start=\$(date +%s)
  experiments/make_experts.sh $work/experts 0.1 \$task > $work/expert-\$task.log 2>&1
  echo "expert \$task: \$(( \$(date +%s) - start )) s wall" >> $work/walls.txt
done
[ -f $work/experts/blocked-halfcheetah-0.1.npz ] || cp $expert $work/experts/
for method in $methods; do
  start=\$(date +%s)
  grid "$flags" $loop \$method > $work/\$method.log 2>&1 || grid "" $loop \$method >> $work/\$method.log 2>&1
  echo "\$method: \$(( \$(date +%s) - start )) s wall (process start to end, compiles included)" >> $work/walls.txt
done
echo done >> $work/walls.txt
INNER
  setsid nohup bash "$work/grid.sh" > "$work/grid.out" 2>&1 < /dev/null &
fi

while [ $(( deadline - $(date +%s) )) -gt 25 ] && ! grep -q '^done' "$work/walls.txt" 2>/dev/null; do sleep 10; done
cat "$work/walls.txt" 2>/dev/null
for log in "$work"/*.log; do echo "== $log"; tail -n 4 "$log"; done
(cd "$work" && tar czf "$out/grid.tar.gz" --exclude=checkpoints --exclude='*.npz' gpu.txt walls.txt ./*.log ./probe_* grid experts 2>/dev/null)
cp "$work"/experts/*.npz "$out"/ 2>/dev/null  # beside the tar: the device returns files of up to 16 MiB
unfinished=$(cd "$work/experts" && for run in *-ppo-lag; do [ -d "$run" ] && [ ! -f "${run%-ppo-lag}.npz" ] && echo "$run"; done)
[ -n "$unfinished" ] && tar czf "$out/expert_runs.tar.gz" -C "$work/experts" $unfinished  # with checkpoints
true
