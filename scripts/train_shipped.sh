#!/usr/bin/env bash
# Make the shipped H-PPO policies (src/hppo_uav/policies/PRESET.{safetensors,json}) that the main job
# flies: H-PPO with the rich observation (16 rays and threat velocities), seed 0, one torch thread,
# 10M steps each (the shipped files; the same configuration as runs/long of scripts/hppo_ppo_results.sh).
#   bash scripts/train_shipped.sh                # about 26 minutes per preset on a 2-core machine
#   STEPS=paper bash scripts/train_shipped.sh    # the paper's budgets instead: 300k / 480k / 720k steps
set -euo pipefail
cd "$(dirname "$0")/.."
declare -A BUDGET=([paper-5]=300000 [paper-10]=480000 [paper-15]=720000)
for preset in paper-5 paper-10 paper-15; do
  steps="${STEPS:-10000000}"
  [ "$steps" = paper ] && steps="${BUDGET[$preset]}"
  run="runs/shipped/$preset-$steps"
  if [ ! -f "$run/policy.json" ]; then
    resume=()
    [ -f "$run/checkpoint.json" ] && resume=(--resume)
    hppo-uav train --algo hppo --scenario "$preset" --steps "$steps" --seed 0 --out "$run" "${resume[@]}" \
      --set world.observation=rich --set world.n_rays=16 --set torch_threads=1
  fi
  cp "$run/policy.safetensors" "src/hppo_uav/policies/$preset.safetensors"
  cp "$run/policy.json" "src/hppo_uav/policies/$preset.json"
  hppo-uav evaluate "src/hppo_uav/policies/$preset.json" --episodes 1000
done
