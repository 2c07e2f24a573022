#!/usr/bin/env bash
# The per-preset ablation of docs/sensing.md ("Each option on every preset"): flat PPO at today's
# defaults, each preset's paper budget, seeds 0-2, one observation, reward or memory option at a time
# (and the three that helped on paper-5's validation scenarios together; last, the GRU on top of the
# best inputs and reward, training behind the shield, and the tracked threats), every run tested on the 1,000 test scenarios
# of its preset:
#   bash scripts/sensing_ablation_runs.sh [OPTION...]     # default: every option below, in this order
#   SHIELD=recover bash scripts/sensing_ablation_runs.sh OPTION   # also (or, on finished runs, only) the
#                                                                # same test scenarios behind the safety shield
#   python -m hppo_uav.experiments.targets --summarize runs/ablation   # the table
# The base (the paper's observation and reward) and 16 rays with border rays are the runs of
# results/sensing/rays6-shield and results/sensing/rays16-border-shield (same defaults, same seeds).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/ablation}
declare -A SETS=(
  [rays16]="world.n_rays=16"
  [border]="world.border_rays=true"
  [aligned]="world.reward.mode=aligned"
  [sincos]="world.angles=sincos"
  [stack4]="world.frame_stack=4"
  [closing]="world.ray_closing_speed=true"
  # memory: the GRU policy (docs/recurrent.md), with the paper's observation and reward
  [gru]="low.recurrent=gru"
  # the options that helped on paper-5's validation scenarios (docs/sensing.md, first section), together
  [rays16-border-sincos]="world.n_rays=16 world.border_rays=true world.angles=sincos"
  # and with the aligned reward, which kept a 10M-step run on paper-10 from collecting the paper's
  # reward instead of arriving (docs/performance.md)
  [rays16-border-sincos-aligned]="world.n_rays=16 world.border_rays=true world.angles=sincos world.reward.mode=aligned"
  # the GRU on top of the best inputs and reward at the paper's budgets (docs/sensing.md)
  [rays16-border-sincos-aligned-gain-gru]="world.n_rays=16 world.border_rays=true world.angles=sincos world.reward.mode=aligned world.reward.motion_from_gain=true low.recurrent=gru"
  # the best inputs and reward, trained behind the shield (docs/sensing.md, "Training behind the shield"):
  # a vetoed action replaced and paid -10 or -50, or (shieldend) ending the episode with -50
  [rays16-border-sincos-aligned-gain-shield10]="world.n_rays=16 world.border_rays=true world.angles=sincos world.reward.mode=aligned world.reward.motion_from_gain=true train_shield=true shield_penalty=-10"
  [rays16-border-sincos-aligned-gain-shield50]="world.n_rays=16 world.border_rays=true world.angles=sincos world.reward.mode=aligned world.reward.motion_from_gain=true train_shield=true shield_penalty=-50"
  [rays16-border-sincos-aligned-gain-shieldend50]="world.n_rays=16 world.border_rays=true world.angles=sincos world.reward.mode=aligned world.reward.motion_from_gain=true train_shield=true shield_penalty=-50 shield_ends=true"
  # the best inputs and reward with the tracker's picture of the 4 nearest threats in range (what the
  # shield knows: their edge distance, bearing, size and velocity; docs/sensing.md)
  [rays16-border-sincos-aligned-gain-track4]="world.n_rays=16 world.border_rays=true world.angles=sincos world.reward.mode=aligned world.reward.motion_from_gain=true world.tracked_threats=4"
)
ORDER=(rays16 border aligned sincos stack4 closing rays16-border-sincos rays16-border-sincos-aligned gru
       rays16-border-sincos-aligned-gain-gru rays16-border-sincos-aligned-gain-shield10
       rays16-border-sincos-aligned-gain-shield50 rays16-border-sincos-aligned-gain-shieldend50
       rays16-border-sincos-aligned-gain-track4)
[ $# -gt 0 ] && ORDER=("$@")
for opt in "${ORDER[@]}"; do
  [ -n "${SETS[$opt]:-}" ] || { echo "$0: unknown option '$opt' (one of: ${!SETS[*]})" >&2; exit 2; }
  sets=()
  for kv in ${SETS[$opt]}; do sets+=(--set "$kv"); done
  python -m hppo_uav.experiments.targets --budget paper --algos ppo \
    --scenarios paper-5 paper-10 paper-15 --seeds 0 1 2 --workers 2 --out "$OUT" \
    --tag "$opt" "${sets[@]}" ${SHIELD:+--shield "$SHIELD"}
done
