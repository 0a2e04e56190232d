#!/usr/bin/env bash
# Where UAICRL's HalfCheetah iteration spends its time on a GPU, with XLA's default flags and with
# while loops and conditionals captured into CUDA graphs (XLA command buffers), which removes the
# host round trip per loop iteration that a chain of 1000 small MJX steps otherwise pays.
# usage: experiments/icrl_gpu_profile.sh OUT_DIR [SECONDS_IN_ALL]   (phases print as they finish)
set -u
out=${1:?usage: experiments/icrl_gpu_profile.sh OUT_DIR [SECONDS_IN_ALL]}
deadline=$(( $(date +%s) + ${2:-570} ))
left() { echo $(( deadline - $(date +%s) )); }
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
for variant in default graphs; do
  flags=""; [ "$variant" = graphs ] && flags=$graphs
  budget=$(left); [ "$variant" = default ] && budget=$(( budget * 11 / 20 ))
  XLA_FLAGS=$flags timeout "$budget" uaicrl bench icrl --env blocked-halfcheetah \
    --expert experts/blocked-halfcheetah-0.1.npz --seeds 4 --repeats 1 --json "$out/icrl_$variant.json" \
    > "$out/icrl_$variant.log" 2>&1
  echo "icrl $variant (rc $?, ${budget} s allowed):"; tail -n 14 "$out/icrl_$variant.log"
done
