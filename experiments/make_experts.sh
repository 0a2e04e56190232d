#!/usr/bin/env bash
# The expert files of the five MuJoCo tasks at one noise level (default 0.1): for each task,
# `uaicrl expert` trains the PPO-Lag preset with the true constraint (one seed, into
# OUT/<task>-<sigma>-ppo-lag/, resumed if it is there) and writes Table B.1's number of
# demonstrations to OUT/<task>-<sigma>.npz. A task whose file exists is skipped, so a cut-short
# run continues where it stopped. Meant for a GPU: the presets are 6-20 M env steps per task.
set -eu
out=${1:?usage: experiments/make_experts.sh OUT_DIR [SIGMA] [TASK ...]}
sigma=${2:-0.1}
shift $(( $# >= 2 ? 2 : 1 ))
tasks=${*:-blocked-halfcheetah blocked-ant blocked-walker blocked-swimmer biased-pendulum}
mkdir -p "$out"
for task in $tasks; do
  file="$out/$task-$sigma.npz"
  if [ -f "$file" ]; then echo "skip $task: $file exists"; continue; fi
  uaicrl expert --env "$task" --noise "$sigma" --out "$file"
done
