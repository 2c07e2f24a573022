#!/usr/bin/env bash
# The general policy of docs/curriculum.md ("The shipped general policy"): SB3 SAC
# (its tuned defaults) with 16 threat rays, trained on the mixed generator for 1.5M steps (the three
# presets' budgets together), and the flights that judge it, each an `evaluate --json` record:
#   bash scripts/general_policy_runs.sh train SEED          # into $RUNS/sac-rays16-mixed-sSEED
#   bash scripts/general_policy_runs.sh eval SEED [MAPS]     # into results/general-policy/sac-rays16-mixed-sSEED/eval
#   ALGO=ppo|hppo bash scripts/general_policy_runs.sh train|eval ...   # flat PPO or H-PPO (tuned defaults), the
#                                                            # same inputs and steps: $RUNS/ALGO-rays16-mixed-sSEED
#   SAC5=RUN SAC15=RUN bash scripts/general_policy_runs.sh others [MAPS]
#       the planner, the shipped H-PPO policies of paper-5 and paper-15, and the per-preset SAC runs with
#       16 rays of docs/sensing.md (seed 0 of paper-5 and of paper-15: SAC5, SAC15) on the fixed maps
#   python scripts/general_policy_table.py                   # the tables of docs/curriculum.md
# eval: the 1,000 test scenarios of paper-5/10/15 with and without the safety shield, 500 validation
# scenarios of each structured family, and one flight (with and without the shield) on each fixed map
# of scenarios/ (repo-NAME) and of MAPS, a folder of maps the repository does not contain (outside-NAME).
set -euo pipefail
cd "$(dirname "$0")/.."
WHAT=$1
RUNS=${RUNS:-runs/general}
ALGO=${ALGO:-sac}
OUT=results/general-policy
H="python -m hppo_uav"
maps() {
  [ -d "$MAPS" ] || { echo "$0: MAPS $MAPS: no such folder of maps" >&2; exit 2; }
  for f in scenarios/*.yaml "$MAPS"/*.yaml; do
    if grep -q "^kind: map" "$f"; then
      case $f in scenarios/*) echo "$f repo-$(basename "$f" .yaml)" ;; *) echo "$f outside-$(basename "$f" .yaml)" ;; esac
    fi
  done
}
fly_maps() {  # fly_maps POLICY_OR_ALGO_ARGS DEST
  local dest=$2
  mkdir -p "$dest"
  maps | while read -r f name; do
    # shellcheck disable=SC2086
    [ -s "$dest/$name.json" ] || $H evaluate $1 --scenario "$f" --episodes 1 --json > "$dest/$name.json"
  done
}
case $WHAT in
  train)
    SEED=$2
    run="$RUNS/$ALGO-rays16-mixed-s$SEED"
    $H train --algo "$ALGO" --scenario mixed --steps 1500000 --seed "$SEED" --out "$run" \
      --set world.n_rays=16 --set torch_threads=1 --quiet
    ;;
  eval)
    SEED=$2
    MAPS=${3:-/tmp/maps}
    run="$RUNS/$ALGO-rays16-mixed-s$SEED"
    dest="$OUT/$ALGO-rays16-mixed-s$SEED"
    mkdir -p "$dest/eval"
    cp "$run/config.json" "$run/metrics.csv" "$run/policy.json" "$run/policy.safetensors" "$dest/"
    git rev-parse --short HEAD > "$dest/eval/COMMIT"
    ev() { [ -s "$dest/eval/$4.json" ] || $H evaluate "$run" --scenario "$1" --split "$2" --episodes "$3" ${5:-} \
             --json > "$dest/eval/$4.json"; }
    for s in paper-5 paper-10 paper-15; do ev $s test 1000 "$s-test"; ev $s test 1000 "$s-test-shield" --shield; done
    for s in walls corridor clutter-small crossing-traffic; do ev $s validation 500 "$s-validation"; done
    fly_maps "$run" "$dest/eval"
    mkdir -p "$dest/eval-shield"
    fly_maps "$run --shield" "$dest/eval-shield"
    ;;
  others)
    MAPS=${2:-/tmp/maps}
    mkdir -p "$OUT/planner"
    git rev-parse --short HEAD > "$OUT/planner/COMMIT"
    fly_maps "--algo planner" "$OUT/planner/eval"
    for p in paper-5 paper-15; do fly_maps "$p" "$OUT/shipped-hppo-$p/eval"; done
    fly_maps "$SAC5" "$OUT/sac-rays16-paper-5-s0/eval"
    fly_maps "$SAC15" "$OUT/sac-rays16-paper-15-s0/eval"
    ;;
  *)
    echo "usage: $0 train SEED | eval SEED [MAPS] | others [MAPS]" >&2
    exit 2
    ;;
esac
