#!/usr/bin/env bash
# MJX's line search as its masked scan against a while loop (envs.mjx_solver; the same numbers), timed
# in one command on one GPU: `uaicrl bench env` of each task and batch below, both line searches
# back to back (50 steps, best of 2 after an untimed run; the rows go to OUT/line_search.jsonl).
# Batches: 4 seeds x 512 envs (the PPO presets' rollout) and 4 x 10 (a sampling chain's).
# usage: experiments/line_search_gpu.sh OUT_DIR [TASK:PHYSICS ...]
set -u
out=${1:?usage: experiments/line_search_gpu.sh OUT_DIR [TASK:PHYSICS ...]}
shift
cases=${*:-blocked-ant:faithful blocked-halfcheetah:fast blocked-walker:fast}
source "$(dirname "$0")/gpu_common.sh"
mkdir -p "$out"
print_versions | tee "$out/gpu.txt"
for case in $cases; do
  for envs_per_seed in 512 10; do
    for line_search in scan while; do
      timeout 200 uaicrl bench env --env "${case%:*}" --physics "${case#*:}" --num-envs "$envs_per_seed" --seeds 4 \
        --steps 50 --repeats 2 --line-search "$line_search" --json "$out/row.json" | tee -a "$out/gpu.txt" &&
        python3 -c 'import json, sys; print(json.dumps(json.load(open(sys.argv[1]))))' "$out/row.json" >> "$out/line_search.jsonl"
    done
  done
done
rm -f "$out/row.json"
