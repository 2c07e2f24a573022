#!/usr/bin/env bash
# Make the shipped policies (src/hppo_uav/policies/NAME.{safetensors,json}):
# - general: the policy the main job flies by default, one for every scenario: SB3 SAC with 16 threat
#   rays, trained on the mixed generator for 1.5M steps, seed 0 (scripts/general_policy_runs.sh,
#   docs/curriculum.md); about 30-35 minutes on one core;
# - paper-5, paper-10, paper-15: H-PPO with the rich observation (16 rays and threat velocities),
#   seed 0, one torch thread, 10M steps each, at the first defaults of the PPO core (4 epochs, value
#   clipping, initial log-std 0, the rate annealed to zero), given explicitly here since the tuned
#   defaults replaced them. The shipped files were trained so at commit d4d7010 (their policy.json);
#   about 26 minutes per preset on a 2-core machine. Retrains at the first tuning's defaults with flat
#   PPO's best 10M inputs and reward, and with this recipe at today's defaults (where the low level's
#   std collapses over 10M steps), were tried and not shipped: scripts/hppo_tuned_10M_runs.sh and
#   docs/sensing.md, "H-PPO at 10M steps with the first tuning's defaults" and "... with the shipped
#   recipe at today's defaults".
#   bash scripts/train_shipped.sh                # all four
#   ONLY=general bash scripts/train_shipped.sh   # the general policy only (ONLY=hppo: the three H-PPO ones)
#   ONLY=hppo PRESETS=paper-10 bash scripts/train_shipped.sh   # one H-PPO policy
#   STEPS=paper bash scripts/train_shipped.sh    # H-PPO at the paper's budgets instead: 300k / 480k / 720k steps
set -euo pipefail
cd "$(dirname "$0")/.."
declare -A BUDGET=([paper-5]=300000 [paper-10]=480000 [paper-15]=720000)
if [ "${ONLY:-}" != hppo ]; then
  run="${RUNS:-runs/general}/sac-rays16-mixed-s0"
  [ -f "$run/policy.json" ] || RUNS="$(dirname "$run")" bash scripts/general_policy_runs.sh train 0
  cp "$run/policy.safetensors" src/hppo_uav/policies/general.safetensors
  cp "$run/policy.json" src/hppo_uav/policies/general.json
  hppo-uav evaluate general --scenario paper-5 --episodes 1000
fi
[ "${ONLY:-}" = general ] && exit 0
for preset in ${PRESETS:-paper-5 paper-10 paper-15}; do
  steps="${STEPS:-10000000}"
  [ "$steps" = paper ] && steps="${BUDGET[$preset]}"
  run="runs/shipped/$preset-$steps"
  if [ ! -f "$run/policy.json" ]; then
    resume=()
    [ -f "$run/checkpoint.json" ] && resume=(--resume)
    hppo-uav train --algo hppo --scenario "$preset" --steps "$steps" --seed 0 --out "$run" "${resume[@]}" \
      --set world.observation=rich --set world.n_rays=16 --set torch_threads=1 --quiet \
      --set low.update_epochs=4 --set low.clip_vloss=true --set low.init_log_std=0.0
  fi
  cp "$run/policy.safetensors" "src/hppo_uav/policies/$preset.safetensors"
  cp "$run/policy.json" "src/hppo_uav/policies/$preset.json"
  hppo-uav evaluate "src/hppo_uav/policies/$preset.json" --episodes 1000
done
