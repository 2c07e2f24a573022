#!/usr/bin/env bash
# Flat PPO with 16 rays and border rays taught by the planner (docs/teacher.md, "On every preset"):
# the paper's budget of PRESET, the teacher's defaults but one flight worker (two runs share a 2-core
# machine), then the preset's 1,000 test scenarios:
#   bash scripts/teacher_presets_runs.sh PRESET SEED     # into $RUNS/ppo-rays16-border-PRESET-sSEED
# The record goes to results/teacher/ppo-rays16-border-PRESET-sSEED/ (config, metrics, teacher
# progress, eval-test.json); the same runs without the teacher are results/sensing/rays16-border-shield.
set -euo pipefail
cd "$(dirname "$0")/.."
PRESET=$1
SEED=$2
RUNS=${RUNS:-runs/teacher}
run="$RUNS/ppo-rays16-border-$PRESET-s$SEED"
rec="results/teacher/ppo-rays16-border-$PRESET-s$SEED"
H="python -m hppo_uav"
if [ ! -s "$run/policy.safetensors" ]; then
  $H train --algo ppo --scenario "$PRESET" --teacher planner --seed "$SEED" --out "$run" --quiet \
    --set world.n_rays=16 --set world.border_rays=true --set torch_threads=1 --set teacher.workers=1 \
    $( [ -f "$run/checkpoint.json" ] || [ -f "$run/teacher/teacher.json" ] && echo --resume )
fi
mkdir -p "$rec/teacher"
cp "$run/config.json" "$run/metrics.csv" "$run/policy.json" "$rec/"
cp "$run/teacher/"*.json "$rec/teacher/" 2>/dev/null || true
if [ ! -s "$rec/eval-test.json" ]; then
  $H evaluate "$run" --split test --episodes 1000 --json > "$rec/eval-test.json.part"
  mv "$rec/eval-test.json.part" "$rec/eval-test.json"
fi
