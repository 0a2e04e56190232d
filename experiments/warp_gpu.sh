#!/usr/bin/env bash
# MuJoCo Warp against MJX's JAX code on one GPU, in one command (env.impl = jax | warp): the env
# step of the batches a run steps (4 seeds x 10 envs: a sampling chain; 4 x 2048: HalfCheetah's
# forward step; 4 x 512: Ant's and Walker's), then `uaicrl bench icrl` of UAICRL's HalfCheetah
# preset with each implementation while time is left. JAX's side loops MJX's solver as the grid
# does (solver_loop scan). Needs warp-lang importable (the wheel, or WARP_TAR=FILE: a tar.xz of the
# installed package, unpacked into the first folder of PYTHONPATH; experiments/pack_warp.sh makes it).
# usage: [WARP_TAR=FILE] experiments/warp_gpu.sh OUT_DIR [SECONDS_IN_ALL]
set -u
out=${1:?usage: experiments/warp_gpu.sh OUT_DIR [SECONDS_IN_ALL]}
deadline=$(( $(date +%s) + ${2:-570} ))
mkdir -p "$out"
source "$(dirname "$0")/gpu_common.sh"
if [ -n "${WARP_TAR:-}" ]; then tar xJf "$WARP_TAR" -C "${PYTHONPATH%%:*}" || exit 1; fi
print_versions | tee "$out/gpu.txt"
python3 -c 'import warp; warp.init(); print("warp", warp.__version__)' 2>&1 | grep -v '^Module' | tee -a "$out/gpu.txt"

probe() {  # TASK PHYSICS SEEDS ENVS STEPS IMPL: "<env steps/s> <ms per step> <compile s>"
  local name="$out/env_$1_$2_$3x$4_$6" left=$(( deadline - $(date +%s) - 15 ))
  [ "$left" -gt 30 ] || { echo "skipped: ${left} s left"; return; }
  [ "$left" -lt 240 ] || left=240
  env_probe "$left" "$name.json" --env "$1" --physics "$2" --seeds "$3" --num-envs "$4" --steps "$5" \
    --impl "$6" --solver-loop scan
}

echo "task physics seeds envs steps impl: env steps/s, ms per step, compile s" | tee -a "$out/gpu.txt"
for case in "blocked-halfcheetah fast 4 10 200" "blocked-halfcheetah fast 4 2048 50" \
  "blocked-ant faithful 4 10 30" "blocked-ant faithful 4 512 30" "blocked-walker fast 4 512 50"; do
  for impl in jax warp; do
    echo "$case $impl: $(probe $case $impl || echo failed)" | tee -a "$out/gpu.txt"
  done
done
for impl in jax warp; do
  left=$(( deadline - $(date +%s) - 20 ))
  [ "$left" -gt 60 ] || { echo "bench icrl $impl: skipped, ${left} s left" | tee -a "$out/gpu.txt"; continue; }
  timeout "$left" uaicrl bench icrl --env blocked-halfcheetah --expert experts/blocked-halfcheetah-0.1.npz \
    --seeds 4 --repeats 1 --set env.solver_loop=scan --set env.impl=$impl --json "$out/icrl_$impl.json" \
    > "$out/icrl_$impl.log" 2>&1
  echo "bench icrl $impl (rc $?):" | tee -a "$out/gpu.txt"; grep -v '^Module' "$out/icrl_$impl.log" | tail -n 8 | tee -a "$out/gpu.txt"
done
