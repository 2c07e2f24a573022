#!/usr/bin/env bash
# The flights that judge the shipped policies (docs/sensing.md, "The shipped H-PPO policies"), each an
# `evaluate --json` record under results/shipped-policies/:
#   bash scripts/shipped_policies_flights.sh test [PRESET ...]  # each shipped H-PPO policy (or those named)
#                                                      # on the 1,000 test scenarios of its preset, without
#                                                      # and behind the default shield
#   bash scripts/shipped_policies_flights.sh maps MAPS # one flight per fixed map of scenarios/ (repo-NAME) and of
#                                                      # MAPS, a folder of maps the repository does not contain
#                                                      # (outside-NAME), without and behind the shield
#   python scripts/shipped_policies_table.py           # the tables of the docs
# The flyers on the maps: the shipped general policy, the three shipped H-PPO policies, the H-PPO policies
# shipped before them (results/earlier-shipped-policies/hppo-rich-first-defaults) and the planner with
# full knowledge (no shield). Resumable: a finished record is not flown again. Each folder's COMMIT names
# the commit that flew it.
set -euo pipefail
cd "$(dirname "$0")/.."
WHAT=${1:-}
OUT=results/shipped-policies
H="python -m hppo_uav"
EARLIER=results/earlier-shipped-policies/hppo-rich-first-defaults
record() {  # record DEST ARGS...: one evaluate --json into DEST unless it exists
  local dest=$1
  shift
  [ -s "$dest" ] && return 0
  mkdir -p "$(dirname "$dest")"
  [ -s "$(dirname "$dest")/COMMIT" ] || git rev-parse --short HEAD > "$(dirname "$dest")/COMMIT"
  $H evaluate "$@" --json > "$dest.part"
  mv "$dest.part" "$dest"
}
case $WHAT in
  test)
    shift
    [ $# -gt 0 ] || set -- paper-5 paper-10 paper-15
    for p in "$@"; do
      record "$OUT/test/hppo-$p.json" "$p" --episodes 1000
      record "$OUT/test/hppo-$p-shield.json" "$p" --episodes 1000 --shield
    done
    ;;
  maps)
    MAPS=${2:-}
    [ -d "$MAPS" ] || { echo "$0: MAPS '$MAPS': no such folder of maps" >&2; exit 2; }
    for f in scenarios/*.yaml "$MAPS"/*.yaml; do
      grep -q "^kind: map" "$f" || continue
      case $f in scenarios/*) name="repo-$(basename "$f" .yaml)" ;; *) name="outside-$(basename "$f" .yaml)" ;; esac
      record "$OUT/maps/planner/$name.json" --algo planner --scenario "$f" --episodes 1
      for flyer in general paper-5 paper-10 paper-15 earlier-paper-5 earlier-paper-10 earlier-paper-15; do
        case $flyer in earlier-*) policy="$EARLIER/${flyer#earlier-}.json" ;; *) policy=$flyer ;; esac
        record "$OUT/maps/$flyer/$name.json" "$policy" --scenario "$f" --episodes 1
        record "$OUT/maps/$flyer-shield/$name.json" "$policy" --scenario "$f" --episodes 1 --shield
      done
    done
    ;;
  *)
    echo "usage: $0 test | maps MAPS" >&2
    exit 2
    ;;
esac
