#!/usr/bin/env bash
# The general policy of docs/curriculum.md: flat PPO (tuned defaults) trained on the mixed generator,
# and the same on a curriculum from few to many threats ending on it; each flown on paper-5/10/15
# (500 VALIDATION and 1,000 test scenarios), on the structured families (500 validation each), on the
# fixed maps of scenarios/ and on the maps of a folder the repository does not contain (MAPS).
#   bash scripts/curriculum_runs.sh train RUN       # RUN: ppo-mixed-s0 or ppo-curriculum-s0 (1M steps)
#   bash scripts/curriculum_runs.sh eval RUN [MAPS] # its evaluations into results/curriculum/RUN/eval
#   bash scripts/curriculum_runs.sh planner [MAPS]  # the planner on the same fixed maps, 100 of each family
#   bash scripts/curriculum_runs.sh shipped [MAPS]  # the shipped paper-5 and paper-15 policies on those maps
#   python scripts/curriculum_table.py              # the tables of docs/curriculum.md
set -euo pipefail
cd "$(dirname "$0")/.."
WHAT=$1
RUN=${2:-}
MAPS=${3:-/tmp/maps}
RUNS=${RUNS:-/tmp/curriculum-runs}
OUT=results/curriculum
H="python -m hppo_uav"
declare -A SETS=(
  [ppo-mixed-s0]="--scenario mixed"
  [ppo-curriculum-s0]="--scenario mixed --set curriculum=paper-5:0.15,paper-10:0.15,paper-15:0.15,mixed"
)
maps() {  # the fixed maps: scenarios/ (repo-NAME) and MAPS (outside-NAME)
  for f in scenarios/*.yaml; do grep -q "^kind: map" "$f" && echo "$f repo-$(basename "$f" .yaml)"; done
  for f in "$MAPS"/*.yaml; do grep -q "^kind: map" "$f" && echo "$f outside-$(basename "$f" .yaml)"; done
}
case $WHAT in
  train)
    # shellcheck disable=SC2086
    nice -n 10 $H train --algo ppo ${SETS[$RUN]} --steps 1000000 --seed 0 --out "$RUNS/$RUN" --set torch_threads=1 --quiet
    ;;
  eval)
    mkdir -p "$OUT/$RUN/eval"
    cp "$RUNS/$RUN/config.json" "$RUNS/$RUN/metrics.csv" "$RUNS/$RUN/policy.json" "$RUNS/$RUN/policy.safetensors" "$OUT/$RUN/"
    ev() { nice -n 10 $H evaluate "$RUNS/$RUN" --scenario "$1" --split "$2" --episodes "$3" --json > "$OUT/$RUN/eval/$4.json"; }
    for s in paper-5 paper-10 paper-15; do ev $s validation 500 "$s-validation"; ev $s test 1000 "$s-test"; done
    for s in walls corridor clutter-small crossing-traffic; do ev $s validation 500 "$s-validation"; done
    maps | while read -r f name; do ev "$f" test 1 "$name"; done
    ;;
  planner)
    MAPS=${2:-/tmp/maps}
    mkdir -p "$OUT/planner/eval"
    maps | while read -r f name; do
      nice -n 10 $H evaluate --algo planner --scenario "$f" --episodes 1 --json > "$OUT/planner/eval/$name.json"
    done
    for s in walls corridor clutter-small crossing-traffic; do  # the first 100 of the 500 validation scenarios
      nice -n 10 $H evaluate --algo planner --scenario $s --split validation --episodes 100 --json \
        > "$OUT/planner/eval/$s-validation.json"
    done
    ;;
  shipped)  # the shipped per-preset H-PPO policies (10M steps, rich observation) on the same fixed maps
    MAPS=${2:-/tmp/maps}
    for pol in paper-5 paper-15; do
      mkdir -p "$OUT/shipped-$pol/eval"
      maps | while read -r f name; do
        nice -n 10 $H evaluate $pol --scenario "$f" --episodes 1 --json > "$OUT/shipped-$pol/eval/$name.json"
      done
    done
    ;;
esac
