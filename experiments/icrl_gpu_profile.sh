#!/usr/bin/env bash
# Where UAICRL's HalfCheetah iteration spends its time on a GPU: one env step of 40 and 2048 envs
# with XLA's default flags and with while loops captured as CUDA graphs (XLA command buffers; on an
# H100 they made the 40-env step slower, 5.76 against 5.11 ms: docs/benchmarks.md), then `uaicrl
# bench icrl` with the default flags, its phases printed as they finish.
# usage: experiments/icrl_gpu_profile.sh OUT_DIR [SECONDS_IN_ALL]
set -u
out=${1:?usage: experiments/icrl_gpu_profile.sh OUT_DIR [SECONDS_IN_ALL]}
deadline=$(( $(date +%s) + ${2:-570} ))
mkdir -p "$out"
graphs="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE"
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
python3 -c 'import jax, mujoco, brax, flax, optax; print("jax", jax.__version__, "mujoco", mujoco.__version__,
"brax", brax.__version__, "flax", flax.__version__, "optax", optax.__version__)'
for variant in default graphs; do
  flags=""; [ "$variant" = graphs ] && flags=$graphs
  for envs in 40 2048; do
    XLA_FLAGS=$flags timeout 90 uaicrl bench env --env blocked-halfcheetah --num-envs $envs --seeds 1 --steps 200 \
      --repeats 2 --json "$out/env_${variant}_$envs.json" > "$out/env_${variant}_$envs.log" 2>&1
    echo "$variant $envs envs: $(python3 -c 'import json,sys; r=json.load(open(sys.argv[1]))
print(round(r["env_steps_per_s"]), "env steps/s,", round(1e3*r["run_s"]/r["steps"], 2), "ms/step")' \
      "$out/env_${variant}_$envs.json" 2>&1 | tail -1)"
  done
done
left=$(( deadline - $(date +%s) )); [ "$left" -gt 30 ] || left=30
timeout "$left" uaicrl bench icrl --env blocked-halfcheetah \
  --expert experts/blocked-halfcheetah-0.1.npz --seeds 4 --repeats 1 --json "$out/icrl.json" > "$out/icrl.log" 2>&1
echo "bench icrl (rc $?):"; tail -n 14 "$out/icrl.log"
