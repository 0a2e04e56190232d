#!/usr/bin/env bash
# Blocked HalfCheetah, sigma 0.1, the seven ICRL methods, 4 seeds, the full preset budget, one method
# after the other, on one GPU machine across several device commands: `start` picks XLA's flags (the
# default, or while loops as CUDA graphs where they step a small batch faster and the run still goes),
# launches the grid in its own process session (it outlives the command while the machine stays
# warm) and waits; `wait` waits again. Both return before SECONDS and leave the small outputs
# (results, metrics, timing, logs; no checkpoints) in OUT_DIR/grid.tar.gz.
# With REMAKE_EXPERT=1, `start` first remakes the HalfCheetah expert file with make_experts.sh
# (PPO-Lag preset, 4 seeds, best seed, feasible episodes only) and the grid learns from that one;
# otherwise from experts/blocked-halfcheetah-0.1.npz.
# With MAX_SECONDS=S, each method stops cleanly after the first chunk that ends past S seconds and is
# evaluated there (results.json says `stopped_early` and how many iterations ran): set it to what
# is left of a session's device time, so that a run cut by the lease still has its evaluation.
# With PROBE=0, `start` skips the step probes (about a minute) and keeps XLA's default flags.
# SIGTERM to a method's process (`pkill -TERM -f "experiments[.]mujoco_grid run"`) stops it after its chunk in flight, evaluated.
# usage: [REMAKE_EXPERT=1] [MAX_SECONDS=S] [PROBE=0] experiments/hc_grid_gpu.sh start|wait OUT_DIR SECONDS [METHOD ...]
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

step_ms() {  # ms per env step of 40 HalfCheetah envs (a sampling chain's batch) under XLA_FLAGS=$1
  step_probe 40 "$1" "$work/env.json" | cut -d' ' -f2
}

if [ "$mode" = start ]; then
  print_versions | tee "$work/gpu.txt"
  flags=""
  if [ "${PROBE:-1}" = 0 ]; then
    echo "step probes skipped (PROBE=0)" | tee -a "$work/gpu.txt"
  else
    default_ms=$(step_ms "") graphs_ms=$(step_ms "$GRAPHS_FLAGS")
    echo "40 envs, ms per step: default ${default_ms:-failed}, graphs ${graphs_ms:-failed}" | tee -a "$work/gpu.txt"
  fi
  if [ -n "${graphs_ms:-}" ] && python3 -c "import sys; sys.exit(not $graphs_ms < 0.9 * ${default_ms:-1e9})"; then
    flags=$GRAPHS_FLAGS
  fi
  echo "XLA_FLAGS=$flags" | tee -a "$work/gpu.txt"
  expert=experts/blocked-halfcheetah-0.1.npz
  cat > "$work/grid.sh" <<INNER
cd $PWD
grid() {  # XLA_FLAGS METHOD: the HalfCheetah cell of METHOD (resumed if it has a checkpoint)
  XLA_FLAGS="\$1" python3 -m experiments.mujoco_grid run --experts $work/experts --out $work/grid \
    --tasks blocked-halfcheetah --noises 0.1 --methods \$2 --set loop.max_seconds=${MAX_SECONDS:-0}
}
mkdir -p $work/experts
if [ "${REMAKE_EXPERT:-0}" = 1 ]; then
  start=\$(date +%s)
  experiments/make_experts.sh $work/experts 0.1 blocked-halfcheetah > $work/expert.log 2>&1
  echo "expert: \$(( \$(date +%s) - start )) s wall" >> $work/walls.txt
fi
[ -f $work/experts/blocked-halfcheetah-0.1.npz ] || cp $expert $work/experts/
for method in $methods; do
  start=\$(date +%s)
  grid "$flags" \$method > $work/\$method.log 2>&1 || grid "" \$method >> $work/\$method.log 2>&1
  echo "\$method: \$(( \$(date +%s) - start )) s wall (process start to end, compiles included)" >> $work/walls.txt
done
echo done >> $work/walls.txt
INNER
  setsid nohup bash "$work/grid.sh" > "$work/grid.out" 2>&1 < /dev/null &
fi

while [ $(( deadline - $(date +%s) )) -gt 25 ] && ! grep -q '^done' "$work/walls.txt" 2>/dev/null; do sleep 10; done
cat "$work/walls.txt" 2>/dev/null
for log in "$work"/*.log; do echo "== $log"; tail -n 4 "$log"; done
(cd "$work" && tar czf "$out/grid.tar.gz" --exclude=checkpoints gpu.txt walls.txt ./*.log grid experts 2>/dev/null)
true
