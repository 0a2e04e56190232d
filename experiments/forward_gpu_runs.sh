#!/usr/bin/env bash
# The GPU runs of docs/benchmarks.md "Training": `uaicrl bench train` (DLPO, Brax PPO beside it), then
# PPO-Lag and DLPO with the true constraint on Blocked HalfCheetah, sigma 0.1, 4 seeds, the preset
# budget (1000 updates of 10,240 env steps per seed), one after the other (side by side on one GPU
# each goes at a quarter of its rate alone), each stopping gracefully after MAX_SECONDS (0: no limit;
# results.json says how many updates ran). Outputs go under $1; a third argument "no" skips the bench;
# METHODS="dlpo" runs that method alone.
set -u
out=${1:?usage: experiments/forward_gpu_runs.sh OUT_DIR [MAX_SECONDS]}
max_seconds=${2:-0}
bench=${3:-yes}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
if [ "$bench" = yes ]; then
  uaicrl bench train --env blocked-halfcheetah --method dlpo --num-envs 512 --seeds 4 --updates 10 \
    --compare-brax --json "$out/bench_train_dlpo.json" 2>&1 | grep -v '^ \|^[{}]'
fi
for method in ${METHODS:-ppo-lag dlpo}; do
  uaicrl train --env blocked-halfcheetah --noise 0.1 --method "$method" --seeds 4 --seed 0 --out "$out/hc-$method" \
    --set loop.max_seconds="$max_seconds" --set loop.updates_per_call=25 > "$out/hc-$method.log" 2>&1
  tail -n 12 "$out/hc-$method.log"
done
# the PPO-Lag run is also the HalfCheetah expert run (the preset make_experts.sh trains), if it ran its budget
if [ -f "$out/hc-ppo-lag/results.json" ] &&
  python3 -c 'import json, sys; sys.exit(json.load(open(sys.argv[1]))["stopped_early"])' "$out/hc-ppo-lag/results.json"; then
  uaicrl expert --env blocked-halfcheetah --noise 0.1 --policy "$out/hc-ppo-lag" --feasible-only \
    --out "$out/blocked-halfcheetah-0.1.npz"
fi
rm -rf "$out"/hc-*/checkpoints  # large (mjx.Data of every env); the metrics, results and plots stay
