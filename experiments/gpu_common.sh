# Sourced by the GPU scripts: the card and versions line, XLA's CUDA-graph flags, one env-step probe.
GRAPHS_FLAGS="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE"

print_versions() {  # the card, its driver and the package versions, one line each
  nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
  python3 -c 'import jax, mujoco, brax, flax, optax; print("jax", jax.__version__, "mujoco", mujoco.__version__,
"brax", brax.__version__, "flax", flax.__version__, "optax", optax.__version__)'
}

env_probe() {  # SECONDS JSON BENCH_ENV_ARGS...: `uaicrl bench env ARGS --repeats 2` within SECONDS
  # (its log beside JSON); print "<env steps/s> <ms per step> <compile s>"
  local seconds=$1 json=$2
  shift 2
  timeout "$seconds" uaicrl bench env "$@" --repeats 2 --json "$json" > "${json%.json}.log" 2>&1 &&
    python3 -c 'import json,sys; r=json.load(open(sys.argv[1]))
print(round(r["env_steps_per_s"]), round(1e3*r["run_s"]/r["steps"], 3), round(r["compile_s"], 1))' "$json"
}

step_probe() {  # ENVS FLAGS JSON [SOLVER_LOOP]: time 200 HalfCheetah steps of ENVS envs under XLA_FLAGS=FLAGS
  # with MJX's solver looping as SOLVER_LOOP (while); print "<sps> <ms/step> <compile s>"
  XLA_FLAGS=$2 env_probe 150 "$3" --env blocked-halfcheetah --num-envs "$1" --seeds 1 --steps 200 \
    --solver-loop "${4:-while}"
}
