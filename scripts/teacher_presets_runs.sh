#!/usr/bin/env bash
# Flat PPO (or H-PPO) with 16 rays and border rays taught by the planner (docs/teacher.md):
# the paper's budget of PRESET, the teacher's defaults but one flight worker (two runs share a 2-core
# machine), then the preset's 1,000 test scenarios:
#   bash scripts/teacher_presets_runs.sh PRESET SEED     # into $RUNS/ppo-rays16-border-PRESET-sSEED
#   ALGO=hppo OBS=rays16-border-sincos bash scripts/teacher_presets_runs.sh PRESET SEED
#       H-PPO (both levels cloned, the high level on the planner's sub-goals) and/or 16 rays, border rays
#       and sin/cos angles: into $RUNS/ALGO-OBS-PRESET-sSEED; an H-PPO run is also flown on 500
#       validation scenarios (eval-validation.json)
#   ALGO=hppo LEVELS=high ... : H-PPO with only its high level cloned (teacher.hppo_levels=high), the low
#       level trained from scratch: into $RUNS/hppo-OBS-high-PRESET-sSEED
# The record goes to results/teacher/ALGO-OBS-PRESET-sSEED/ (config, metrics, teacher progress,
# eval-test.json); the same runs without the teacher are results/sensing/rays16-border-shield
# (flat PPO, rays16-border), results/sensing/ablation (flat PPO, rays16-border-sincos) and
# results/sensing/hppo-rays16-border-sincos (H-PPO).
set -euo pipefail
cd "$(dirname "$0")/.."
PRESET=$1
SEED=$2
RUNS=${RUNS:-runs/teacher}
ALGO=${ALGO:-ppo}
OBS=${OBS:-rays16-border}
LEVELS=${LEVELS:-both}
case $ALGO in ppo|hppo) ;; *) echo "$0: ALGO=$ALGO: one of ppo, hppo" >&2; exit 2 ;; esac
case $ALGO-$LEVELS in
  *-both) NAME="$ALGO-$OBS" ;;
  hppo-high) NAME="$ALGO-$OBS-high"; SETS_LEVELS=(--set teacher.hppo_levels=high) ;;
  *) echo "$0: LEVELS=$LEVELS: both, or high with ALGO=hppo" >&2; exit 2 ;;
esac
case $OBS in
  rays16-border) SETS=(--set world.n_rays=16 --set world.border_rays=true) ;;
  rays16-border-sincos) SETS=(--set world.n_rays=16 --set world.border_rays=true --set world.angles=sincos) ;;
  *) echo "$0: OBS=$OBS: one of rays16-border, rays16-border-sincos" >&2; exit 2 ;;
esac
run="$RUNS/$NAME-$PRESET-s$SEED"
rec="results/teacher/$NAME-$PRESET-s$SEED"
H="python -m hppo_uav"
if [ ! -s "$run/policy.safetensors" ]; then
  $H train --algo "$ALGO" --scenario "$PRESET" --teacher planner --seed "$SEED" --out "$run" --quiet \
    "${SETS[@]}" ${SETS_LEVELS[@]+"${SETS_LEVELS[@]}"} --set torch_threads=1 --set teacher.workers=1 \
    $( [ -f "$run/checkpoint.json" ] || [ -f "$run/teacher/teacher.json" ] && echo --resume )
fi
mkdir -p "$rec/teacher"
cp "$run/config.json" "$run/metrics.csv" "$run/policy.json" "$rec/"
cp "$run/teacher/"*.json "$rec/teacher/" 2>/dev/null || true
fly() {  # fly SPLIT EPISODES: the run on that split, into $rec/eval-SPLIT.json (kept when done)
  local out="$rec/eval-$1.json"
  [ -s "$out" ] && return
  $H evaluate "$run" --split "$1" --episodes "$2" --json > "$out.part"
  mv "$out.part" "$out"
}
fly test 1000
if [ "$ALGO" = hppo ]; then fly validation 500; fi
