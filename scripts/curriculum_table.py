"""The tables of docs/curriculum.md, from the committed records of results/curriculum (made by
scripts/curriculum_runs.sh) and the per-preset flat PPO runs of results/paper-first-tuning and results/tuning.

    python scripts/curriculum_table.py
"""

from __future__ import annotations

import json
from pathlib import Path

from hppo_uav.stats import mean_ci95, wilson_interval

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "curriculum"
RUNS = {"ppo-mixed-s0": "mixed", "ppo-curriculum-s0": "curriculum"}
PAPER = ("paper-5", "paper-10", "paper-15")
FAMILIES = ("walls", "corridor", "clutter-small", "crossing-traffic")


def _eval(run: str, name: str) -> dict | None:
    path = OUT / run / "eval" / f"{name}.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):  # not run, or still being written
        return None


def _cell(d: dict | None) -> str:
    if d is None:
        return "not run"
    arrived = d["events"].get("arrival", 0)
    lo, hi = wilson_interval(arrived, d["episodes"])
    return f"{100 * d['success_rate']:.1f} ({100 * lo:.1f}-{100 * hi:.1f})"


def _events(d: dict | None) -> str:
    if d is None:
        return ""
    e, n = d["events"], d["episodes"]
    return " / ".join(f"{1000 * e.get(k, 0) / n:.0f}" for k in ("collision", "out_of_bounds", "timeout"))


def _seeds(pattern: str) -> str:
    values = [json.loads(p.read_text())["success_rate"] * 100 for p in sorted(ROOT.glob(pattern))]
    if not values:
        return "none"
    mean, lo, hi = mean_ci95(values)
    return f"{mean:.1f} ({lo:.1f}-{hi:.1f}), {len(values)} seeds"


def main() -> None:
    steps = {run: json.loads((OUT / run / "policy.json").read_text())["global_step"]
             for run in RUNS if (OUT / run / "policy.json").is_file()}
    print("### Paper presets: success % (95% Wilson CI); collision / out of bounds / timeout per 1000\n")
    print("| policy | steps | split | " + " | ".join(PAPER) + " | events " + " | events ".join(PAPER) + " |")
    print("|---|---|---|" + "---|" * (2 * len(PAPER)))
    for run, label in RUNS.items():
        for split, n in (("validation", 500), ("test", 1000)):
            ds = [_eval(run, f"{p}-{split}") for p in PAPER]
            print(f"| {label} (one policy) | {steps.get(run, 0):,} | {split} ({n}) | "
                  + " | ".join(_cell(d) for d in ds) + " | " + " | ".join(_events(d) for d in ds) + " |")
    tuned = _seeds("results/tuning/ppo-round*/ppo-nvc-ls1-e10-paper-5-paper-s*/eval.json")
    print(f"| per preset: results/tuning nvc-ls1-e10 (the first tuning's defaults) | 303,104 | validation (500) "
          f"| {tuned} | not run | not run | | | |")
    cells = [_seeds(f"results/paper-first-tuning/records/ppo-{p}-paper-s*/eval.json") for p in PAPER]
    print("| per preset: results/paper-first-tuning flat PPO (mean, 95% CI over seeds) | 303,104 / 483,328 / 720,896 | "
          "test (1000) | " + " | ".join(cells) + " | | | |")
    print("\n### Structured families (500 validation scenarios each): success % (95% CI); "
          "collision / out of bounds / timeout per 1000\n")
    print("| policy | " + " | ".join(FAMILIES) + " |")
    print("|---|" + "---|" * len(FAMILIES))
    for run, label in [*RUNS.items(), ("planner", "planner (the first 100 of them)")]:
        ds = [_eval(run, f"{f}-validation") for f in FAMILIES]
        print(f"| {label} | " + " | ".join(f"{_cell(d)}; {_events(d)}" if d else "not run" for d in ds) + " |")
    print("\n### Fixed maps (one flight each: the policy and the maps are deterministic)\n")
    flyers = [*RUNS, "shipped-paper-5", "shipped-paper-15", "planner"]
    names = sorted({p.stem for run in flyers for p in (OUT / run / "eval").glob("repo-*.json")}
                   | {p.stem for run in flyers for p in (OUT / run / "eval").glob("outside-*.json")})
    print("| map | " + " | ".join([*RUNS.values(), "shipped paper-5 (H-PPO)", "shipped paper-15 (H-PPO)", "planner"])
          + " |")
    print("|---|" + "---|" * len(flyers))
    for name in names:
        row = []
        for run in flyers:
            d = _eval(run, name)
            if d is None:
                row.append("not run")
            else:
                event = max(d["events"], key=d["events"].get)
                t = d.get("mean_flight_time_s")
                row.append(f"{event} ({t:.0f} s)" if event == "arrival" else event)
        print(f"| {name} | " + " | ".join(row) + " |")
    print()
    for run in flyers:
        for where in ("repo", "outside"):
            ds = [d for n in names if n.startswith(where) and (d := _eval(run, n)) is not None]
            if ds:
                ok = sum(d["events"].get("arrival", 0) for d in ds)
                print(f"{run}: {ok} of {len(ds)} {where} maps arrived")


if __name__ == "__main__":
    main()
