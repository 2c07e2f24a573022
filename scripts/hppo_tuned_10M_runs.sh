#!/usr/bin/env bash
# H-PPO at 10M steps with the first tuning's defaults and flat PPO's best 10M inputs and reward, tried as the
# shipped H-PPO policies and not shipped (docs/sensing.md, "H-PPO at 10M steps with the first tuning's defaults"):
# 16 threat rays, border rays, sin/cos angles, the aligned reward with R_mot from the distance closed,
# and the low level's KL-target schedule of the 10M-step runs (a constant rate, target_kl 0.02); seed 0,
# one torch thread, 10M steps per preset (about 35 minutes each with two side by side on 2 cores).
# Records under results/hppo-tuned-10M/:
#   bash scripts/hppo_tuned_10M_runs.sh train PRESET      # into runs/hppo-tuned-10M/PRESET; its policy
#                                                         # into results/hppo-tuned-10M/policies/PRESET.*
#   bash scripts/hppo_tuned_10M_runs.sh test [PRESET ...] # the 1,000 test scenarios of the preset, without
#                                                         # and behind the default shield (test/tuned-PRESET*.json)
#   bash scripts/hppo_tuned_10M_runs.sh maps MAPS         # one flight per fixed map of scenarios/ (repo-NAME)
#       and of MAPS, a folder of maps the repository does not contain (outside-NAME), without and behind the
#       shield, by these policies, the ones without border rays where trained, the shipped ones (general,
#       paper-5/10/15) and the planner (maps/FLYER/)
#   python scripts/hppo_tuned_10M_table.py                # the tables of the docs
#   BORDER=false bash scripts/hppo_tuned_10M_runs.sh train|test PRESET   # the same without border rays:
#       runs/hppo-tuned-10M/PRESET-no-border, policies/PRESET-no-border.*, test/tuned-PRESET-no-border*.json
#   RECIPE=shipped bash scripts/hppo_tuned_10M_runs.sh train|test|maps ...   # the shipped H-PPO policies'
#       own recipe (the rich observation with 16 rays, no border rays, the paper's reward, the rate annealed
#       to zero) at today's defaults of the PPO core, where scripts/train_shipped.sh gives the first defaults:
#       runs/hppo-shipped-recipe-10M/PRESET, records under results/hppo-shipped-recipe-10M/ (test/today-PRESET*.json;
#       maps: the planner, every shipped policy and these; docs/sensing.md, "H-PPO at 10M steps with the
#       shipped recipe at today's defaults"); python scripts/hppo_tuned_10M_table.py --recipe shipped
#   RECIPE=shipped SCHEDULE=kl bash scripts/hppo_tuned_10M_runs.sh train|test PRESET   # the same with the
#       KL-target schedule of the other 10M-step runs (a constant rate, target_kl 0.02): PRESET-kl
# Resumable: a finished record is not flown again. Each folder's COMMIT names the commit that flew it.
set -euo pipefail
cd "$(dirname "$0")/.."
WHAT=${1:-}
BORDER=${BORDER:-true}
case $BORDER in
  true) SUFFIX= ;;
  false) SUFFIX=-no-border ;;
  *) echo "$0: BORDER=$BORDER: true or false" >&2; exit 2 ;;
esac
case ${RECIPE:=best} in
  best)  # flat PPO's best 10M-step inputs and reward, the KL-target schedule
    OUT=results/hppo-tuned-10M RUNS=runs/hppo-tuned-10M NAME=tuned
    TRAIN=(--set world.n_rays=16 --set world.border_rays="$BORDER" --set world.angles=sincos
           --set world.reward.mode=aligned --set world.reward.motion_from_gain=true
           --set low.anneal_lr=false --set low.target_kl=0.02
           --set low.vf_coef=0.5 --set low.init_log_std=-1.0)  # the first tuning's, which the runs had
    FLYERS="general shipped-paper-5 shipped-paper-10 shipped-paper-15 tuned-paper-5 tuned-paper-10 tuned-paper-15
      tuned-paper-5-no-border tuned-paper-10-no-border tuned-paper-15-no-border" ;;
  shipped)  # the shipped policies' inputs and schedule, today's defaults otherwise
    [ "$BORDER" = true ] || { echo "$0: BORDER=false: the shipped recipe has no border rays already" >&2; exit 2; }
    OUT=results/hppo-shipped-recipe-10M RUNS=runs/hppo-shipped-recipe-10M NAME=today
    TRAIN=(--set world.observation=rich --set world.n_rays=16)
    case ${SCHEDULE:=anneal} in
      anneal) ;;
      kl) SUFFIX=-kl TRAIN+=(--set low.anneal_lr=false --set low.target_kl=0.02) ;;
      *) echo "$0: SCHEDULE=$SCHEDULE: anneal or kl" >&2; exit 2 ;;
    esac
    FLYERS="general shipped-paper-5 shipped-paper-10 shipped-paper-15 today-paper-5 today-paper-10 today-paper-15
      today-paper-5-kl today-paper-10-kl today-paper-15-kl" ;;
  *) echo "$0: RECIPE=$RECIPE: best or shipped" >&2; exit 2 ;;
esac
H="python -m hppo_uav"
case $WHAT in
  train)
    p=${2:?train PRESET}
    run=$RUNS/$p$SUFFIX
    if [ ! -f "$run/policy.json" ]; then
      resume=()
      [ -f "$run/checkpoint.json" ] && resume=(--resume)
      $H train --algo hppo --scenario "$p" --steps 10000000 --seed 0 --out "$run" "${resume[@]}" \
        "${TRAIN[@]}" --set torch_threads=1 --quiet
    fi
    mkdir -p "$OUT/policies"
    cp "$run/policy.json" "$OUT/policies/$p$SUFFIX.json"
    cp "$run/policy.safetensors" "$OUT/policies/$p$SUFFIX.safetensors"
    cp "$run/metrics.csv" "$OUT/policies/$p$SUFFIX-metrics.csv"
    ;;
  test)
    shift
    [ $# -gt 0 ] || set -- paper-5 paper-10 paper-15
    for p in "$@"; do
      echo "$OUT/test/$NAME-$p$SUFFIX.json $OUT/policies/$p$SUFFIX.json --episodes 1000"
      echo "$OUT/test/$NAME-$p$SUFFIX-shield.json $OUT/policies/$p$SUFFIX.json --episodes 1000 --shield"
    done | python scripts/evaluate_many.py  # a finished record is not flown again
    ;;
  maps)
    MAPS=${2:-}
    [ -d "$MAPS" ] || { echo "$0: MAPS '$MAPS': no such folder of maps" >&2; exit 2; }
    for f in scenarios/*.yaml "$MAPS"/*.yaml; do
      grep -q "^kind: map" "$f" || continue
      case $f in scenarios/*) name="repo-$(basename "$f" .yaml)" ;; *) name="outside-$(basename "$f" .yaml)" ;; esac
      echo "$OUT/maps/planner/$name.json --algo planner --scenario $f --episodes 1"
      for flyer in $FLYERS; do
        case $flyer in
          $NAME-*) policy="$OUT/policies/${flyer#"$NAME"-}.json"; [ -f "$policy" ] || continue ;;  # not trained yet
          *) policy=${flyer#shipped-} ;;
        esac
        echo "$OUT/maps/$flyer/$name.json $policy --scenario $f --episodes 1"
        echo "$OUT/maps/$flyer-shield/$name.json $policy --scenario $f --episodes 1 --shield"
      done
    done | python scripts/evaluate_many.py  # one process for all the flights; a finished record is not flown again
    ;;
  *)
    echo "usage: $0 train PRESET | test [PRESET ...] | maps MAPS" >&2
    exit 2
    ;;
esac
