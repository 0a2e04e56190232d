#!/usr/bin/env bash
# The expert files of the MuJoCo tasks at one noise level (default 0.1). For each task: the PPO-Lag
# preset with the true constraint, 4 seeds in one program (OUT/<task>-<sigma>-ppo-lag/, resumed if it
# is there), then Table B.1's number of demonstrations from the best seed's policy (`uaicrl expert
# --policy --feasible-only`: fewest violations, then most feasible reward; only episodes that never
# pay the true cost) in OUT/<task>-<sigma>.npz. A task whose file
# exists is skipped, so a cut-short run continues where it stopped. Meant for a GPU: the presets are
# 6-20 M env steps per seed and task. The tasks run one after the other: these runs are
# latency-bound, and runs side by side on one GPU each go at a quarter of one run's rate
# (docs/benchmarks.md).
#   MAX_SECONDS=S     stop each training gracefully after S seconds; no expert file is written for a
#                     run stopped short of its budget (run the script again to continue it)
set -u
out=${1:?usage: experiments/make_experts.sh OUT_DIR [SIGMA] [TASK ...]}
sigma=${2:-0.1}
shift $(( $# >= 2 ? 2 : 1 ))
tasks=${*:-blocked-halfcheetah blocked-ant blocked-walker blocked-swimmer biased-pendulum}
max_seconds=${MAX_SECONDS:-0}
mkdir -p "$out"

expert_of() {
  local task=$1 file="$out/$1-$sigma.npz" run="$out/$1-$sigma-ppo-lag"
  if [ -f "$file" ]; then echo "skip $task: $file exists"; return; fi
  if [ -f "$run/config.json" ]; then
    uaicrl train --out "$run" --resume --set loop.max_seconds="$max_seconds" || return
  else
    uaicrl train --env "$task" --noise "$sigma" --method ppo-lag --seeds 4 --out "$run" \
      --set loop.max_seconds="$max_seconds" || return
  fi
  if python3 -c 'import json, sys; sys.exit(json.load(open(sys.argv[1]))["stopped_early"])' "$run/results.json"; then
    uaicrl expert --env "$task" --noise "$sigma" --policy "$run" --feasible-only --out "$file"
  else
    echo "$task: training stopped at MAX_SECONDS before its budget; run the script again to continue"
  fi
}

for task in $tasks; do expert_of "$task"; done
