#!/usr/bin/env bash
# The shipped policies on the polygon-clutter presets, with and without the safety shield, on 200
# validation scenarios each (docs/sensing.md, "Polygon zones"). Writes one evaluate --json per flight
# set into results/sensing/shield-polygons/ (OUT=DIR to change), then prints the table.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-results/sensing/shield-polygons}
mkdir -p "$OUT"
git rev-parse --short HEAD > "$OUT/COMMIT"
for policy in paper-5 paper-15; do
  for scenario in clutter-12 clutter-24; do
    for shield in "" "--shield"; do
      f="$OUT/$policy-on-$scenario${shield:+-shield}.json"
      [ -s "$f" ] || hppo-uav evaluate "$policy" --scenario "$scenario" --episodes 200 --split validation \
        $shield --json > "$f"
    done
  done
done
python - "$OUT" <<'PY'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
print(f"commit {(out / 'COMMIT').read_text().strip()}; 200 validation scenarios each")
print("| policy | scenario | shield | success % (95% CI) | collisions | out of bounds | timeouts | vetoes per 100 decisions |")
print("|---|---|---|---|---|---|---|---|")
for f in sorted(out.glob("*.json")):
    d = json.loads(f.read_text())
    ev, sh = d["events"], d.get("shield")
    lo, hi = d["success_ci95"]
    veto = f"{100 * sh['interventions'] / sh['decisions']:.2f}" if sh else "-"
    print(f"| {d['policy']} | {d['scenario']} | {'yes' if sh else 'no'} | {100 * d['success_rate']:.1f} "
          f"({100 * lo:.1f}-{100 * hi:.1f}) | {ev.get('collision', 0)} | {ev.get('out_of_bounds', 0)} | "
          f"{ev.get('timeout', 0)} | {veto} |")
PY
