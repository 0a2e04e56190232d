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
source "$(dirname "$0")/gpu_common.sh"
print_versions
for variant in default graphs; do
  flags=""; [ "$variant" = graphs ] && flags=$GRAPHS_FLAGS
  for envs in 40 2048; do
    echo "$variant $envs envs (env steps/s, ms/step): $(step_probe $envs "$flags" "$out/env_${variant}_$envs.json")"
  done
done
left=$(( deadline - $(date +%s) )); [ "$left" -gt 30 ] || left=30
timeout "$left" uaicrl bench icrl --env blocked-halfcheetah \
  --expert experts/blocked-halfcheetah-0.1.npz --seeds 4 --repeats 1 --json "$out/icrl.json" > "$out/icrl.log" 2>&1
echo "bench icrl (rc $?):"; tail -n 14 "$out/icrl.log"
