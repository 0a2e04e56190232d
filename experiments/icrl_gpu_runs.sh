#!/usr/bin/env bash
# ICRL-family methods on one task and noise level of the MuJoCo grid (experiments/mujoco_grid.py),
# 4 seeds per method in one program, the methods at once on the one GPU (each its own process with
# MEM_TOTAL / #methods of the GPU's memory, MEM_TOTAL defaulting to 0.9), each stopping gracefully
# after MAX_SECONDS (0: the whole budget; results.json says how many iterations ran, and the grid
# resumes a cut-short cell). Wall times of methods run together share the GPU: time one method alone
# for a speed claim.
#   experiments/icrl_gpu_runs.sh GRID EXPERTS TASK SIGMA MAX_SECONDS METHOD [METHOD ...]
set -u
grid=${1:?usage: experiments/icrl_gpu_runs.sh GRID EXPERTS TASK SIGMA MAX_SECONDS METHOD [METHOD ...]}
experts=${2:?} task=${3:?} sigma=${4:?} max_seconds=${5:?}
shift 5
methods=${*:?name at least one method}
mkdir -p "$grid"
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
fraction=$(python3 -c "print(round(${MEM_TOTAL:-0.9} / $#, 3))")
for method in $methods; do
  XLA_PYTHON_CLIENT_MEM_FRACTION=$fraction python3 -m experiments.mujoco_grid run --experts "$experts" \
    --out "$grid" --tasks "$task" --noises "$sigma" --methods "$method" --set loop.max_seconds="$max_seconds" \
    > "$grid/$task-$sigma-$method.log" 2>&1 &
done
wait
for method in $methods; do tail -n 10 "$grid/$task-$sigma-$method.log"; done
python3 -m experiments.mujoco_grid table --out "$grid" --tasks "$task"
