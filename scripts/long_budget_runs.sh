#!/usr/bin/env bash
# Flat PPO with 16 rays, border rays and sin/cos angles (flat PPO's best inputs at the paper's budgets,
# docs/sensing.md) at 10M steps on PRESET, with the KL-target schedule of the earlier long runs
# (a constant rate, target_kl 0.02), every 500k steps flown on 200 validation scenarios
# (docs/performance.md, "The best flat-PPO inputs at 10M steps"):
#   bash scripts/long_budget_runs.sh PRESET SEED      # the run into $RUNS/rays16-border-sincos-kl-PRESET-sSEED
#   REWARD=aligned bash scripts/long_budget_runs.sh PRESET SEED   # the aligned reward (world.reward.mode=aligned)
#       instead of the paper's: into $RUNS/rays16-border-sincos-aligned-kl-PRESET-sSEED
#   REWARD=aligned-gain ...   # the aligned reward with R_mot from the distance closed (world.reward.motion_from_gain,
#       docs/environment.md): into $RUNS/rays16-border-sincos-aligned-gain-kl-PRESET-sSEED
# Resumable: run it again after a kill. The record goes to results/long-budget/PRESET/: the curve
# (ppo-rays16-border-sincos-kl-10M-sSEED.json and .txt) and the last policy and the best one on
# validation, each on the 1,000 test scenarios with every episode (...-last-test.json, ...-best-test.json),
# and the run's metrics.csv (...-metrics.csv).
#   SHIELD=recover bash scripts/long_budget_runs.sh PRESET SEED   # also fly both policies behind the default
#       safety shield (the recovery check) on the same 1,000 test scenarios: ...-last-test-shield.json and
#       ...-best-test-shield.json; on a finished run it only adds these tests
#   OBS=paper bash scripts/long_budget_runs.sh PRESET SEED   # the paper's observation and reward (6 rays, the
#       grid's inputs) on the same schedule: into $RUNS/paper-obs-kl-PRESET-sSEED, records ppo-paper-obs-kl-10M-sSEED
#   OBS=rays16-border-sincos-track4 ...   # the same inputs and the 4 nearest tracked threats
#       (world.tracked_threats=4): runs and records named rays16-border-sincos-track4-...
#   STEPS=3000000 ...   # a shorter budget (whole millions): run folders ...-kl-3M-PRESET-sSEED, records
#       ...-kl-3M-sSEED; flat PPO only (its schedule, a constant rate, does not depend on the budget)
#   ALGO=hppo ...   # H-PPO instead of flat PPO (its low level on this schedule, its high level on its own
#       settings, annealed over the run): runs and records named hppo-... instead of ppo-...
set -euo pipefail
cd "$(dirname "$0")/.."
PRESET=$1
SEED=$2
RUNS=${RUNS:-runs/long}
REWARD=${REWARD:-paper}
SHIELD=${SHIELD:-}
ALGO=${ALGO:-ppo}
OBS_SET=${OBS:-rays16-border-sincos}
STEPS=${STEPS:-10000000}
[[ "$STEPS" =~ ^[1-9][0-9]*000000$ ]] || { echo "$0: STEPS=$STEPS: whole millions of steps, e.g. 3000000" >&2; exit 2; }
BUDGET="$((STEPS / 1000000))M"
if [ "$ALGO" = hppo ] && [ "$STEPS" != 10000000 ]; then
  echo "$0: STEPS goes with flat PPO only (H-PPO's high level anneals its rate over the whole budget)" >&2; exit 2
fi
case $ALGO in
  ppo|hppo) ;;
  *) echo "$0: ALGO=$ALGO: ppo or hppo" >&2; exit 2 ;;
esac
SENSE=(--set world.n_rays=16 --set world.border_rays=true --set world.angles=sincos)
case $OBS_SET in
  rays16-border-sincos) ;;
  rays16-border-sincos-track4) SENSE+=(--set world.tracked_threats=4) ;;
  paper) SENSE=(); [ "$REWARD" = paper ] || { echo "$0: OBS=paper goes with the paper's reward only" >&2; exit 2; } ;;
  *) echo "$0: OBS=$OBS_SET: rays16-border-sincos, rays16-border-sincos-track4 or paper" >&2; exit 2 ;;
esac
case $SHIELD in
  ''|recover) ;;
  *) echo "$0: SHIELD=$SHIELD: empty or recover" >&2; exit 2 ;;
esac
GAIN=()
case $REWARD in
  paper) STEM=$OBS_SET; [ "$OBS_SET" = paper ] && STEM=paper-obs ;;
  aligned) STEM=$OBS_SET-aligned ;;
  aligned-gain) STEM=$OBS_SET-aligned-gain; REWARD=aligned; GAIN=(--set world.reward.motion_from_gain=true) ;;
  *) echo "$0: REWARD=$REWARD: one of paper, aligned, aligned-gain" >&2; exit 2 ;;
esac
KL=kl
[ "$BUDGET" = 10M ] || KL="kl-$BUDGET"   # a shorter budget's run folder apart from the 10M one's
run="$RUNS/$STEM-$KL-$PRESET-s$SEED"   # the inputs and reward in the names of the run and its records
[ "$ALGO" = ppo ] || run="$RUNS/$ALGO-$STEM-$KL-$PRESET-s$SEED"
rec="results/long-budget/$PRESET"
name="$ALGO-$STEM-kl-$BUDGET-s$SEED"
mkdir -p "$rec" "$run"
if [ ! -s "$run/$ALGO/results.json" ]; then  # the curve; a resumed run appends to its log
  python benchmarks/bench_time_to_success.py --full --algos "$ALGO" --scenario "$PRESET" --max-steps "$STEPS" \
    --seed "$SEED" --every 500000 --episodes 200 \
    "${SENSE[@]}" --set world.reward.mode="$REWARD" "${GAIN[@]}" \
    --set-"$ALGO" low.anneal_lr=false --set-"$ALGO" low.target_kl=0.02 \
    --out "$run" --json "$rec/$name.json" | tee -a "$run/bench.txt"
fi
cp "$run/bench.txt" "$rec/$name.txt"
cp "$run/$ALGO/metrics.csv" "$rec/$name-metrics.csv"   # python scripts/return_vs_success.py FILE reads it
for which in last best; do
  step=$(python -c "import json, sys; r = json.load(open(sys.argv[1]))[sys.argv[3]]; \
print(r['evals'][-1]['step'] if sys.argv[2] == 'last' else r['best']['step'])" "$rec/$name.json" "$which" "$ALGO")
  for flag in '' ${SHIELD:+--shield}; do
    out="$rec/$name-$which-test${flag:+-shield}.json"
    [ -s "$out" ] && continue
    python -m hppo_uav evaluate "$run/$ALGO/snapshots/$(printf %09d "$step").json" --scenario "$PRESET" \
      --episodes 1000 $flag --json > "$out.part"
    mv "$out.part" "$out"
  done
done
