"""The tables of docs/curriculum.md's section on the general SAC policy, from the records of
results/general-policy (scripts/general_policy_runs.sh) and, beside them, the per-preset SAC runs
with 16 rays (results/sensing) and the general flat PPO policies (results/curriculum).

    python scripts/general_policy_table.py
"""

from __future__ import annotations

import json
from pathlib import Path

from hppo_uav.stats import mean_ci95

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "general-policy"
PAPER = ("paper-5", "paper-10", "paper-15")
FAMILIES = ("walls", "corridor", "clutter-small", "crossing-traffic")
GENERAL = "sac-rays16-mixed-s*"
LEARNERS = {"sac": "SAC", "ppo": "flat PPO", "hppo": "H-PPO"}
"""The learners trained on the mixture with 16 rays for 1.5M steps (ALGO-rays16-mixed-sSEED)."""


def _load(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):  # not run, or still being written
        return None


def _seeds(paths: list[Path]) -> str:
    """Mean success % and its 95% CI over seeds (one record per seed), and the seeds' events per 1000."""
    ds = [d for p in paths if (d := _load(p)) is not None]
    if not ds:
        return "not run"
    values = [100 * d["success_rate"] for d in ds]
    if len(values) == 1:
        head = f"{values[0]:.1f}, 1 seed"
    else:
        mean, lo, hi = mean_ci95(values)
        head = f"{mean:.1f} ({lo:.1f}-{hi:.1f}), {len(values)} seeds"
    n = sum(d["episodes"] for d in ds)
    ev = {k: sum(d["events"].get(k, 0) for d in ds) for k in ("collision", "out_of_bounds", "timeout")}
    return head + "; " + " / ".join(f"{1000 * v / n:.0f}" for v in ev.values())


def _general(name: str, folder: str = "eval", algo: str = "sac") -> list[Path]:
    return sorted(OUT.glob(f"{algo}-rays16-mixed-s*/{folder}/{name}.json"))


def _specialist(preset: str, shield: bool) -> list[Path]:
    """The per-preset SAC runs with 16 rays on the test set (docs/sensing.md)."""
    if preset == "paper-5":
        name = "eval-test-shield-recover.json" if shield else "eval-test.json"
        return sorted(ROOT.glob(f"results/sensing/sac-validation/sac-rays16-paper-5-paper-s*/{name}"))
    name = "eval-shield-recover.json" if shield else "eval.json"
    return sorted(ROOT.glob(f"results/sensing/sac-test/sac-rays16-{preset}-paper-s*/{name}"))


def main() -> None:
    runs = sorted(p.name for p in OUT.glob(GENERAL) if (p / "policy.json").is_file())
    others = sorted(p.name for algo in LEARNERS if algo != "sac"
                    for p in OUT.glob(f"{algo}-rays16-mixed-s*") if (p / "policy.json").is_file())
    steps = {r: json.loads((OUT / r / "policy.json").read_text())["global_step"] for r in [*runs, *others]}
    commits = {r: (OUT / r / "eval" / "COMMIT").read_text().strip() for r in [*runs, *others]
               if (OUT / r / "eval" / "COMMIT").is_file()}
    print("Runs: " + ", ".join(f"{r} ({steps[r]:,} steps, trained at "
                               f"{json.loads((OUT / r / 'policy.json').read_text())['commit']}, flown at "
                               f"{commits.get(r, '?')})" for r in [*runs, *others]) + "\n")
    print("### Paper presets, 1,000 test scenarios: success % (mean and 95% CI over seeds); "
          "collision / out of bounds / timeout per 1000\n")
    print("| policy | shield | " + " | ".join(PAPER) + " |")
    print("|---|---|" + "---|" * len(PAPER))
    for shield in (False, True):
        tail = "-shield" if shield else ""
        print("| SAC, 16 rays, one policy on mixed (1.5M steps) | " + ("yes" if shield else "no") + " | "
              + " | ".join(_seeds(_general(f"{p}-test{tail}")) for p in PAPER) + " |")
        print("| SAC, 16 rays, one run per preset (300k / 480k / 720k steps) | " + ("yes" if shield else "no")
              + " | " + " | ".join(_seeds(_specialist(p, shield)) for p in PAPER) + " |")
        for algo in ("ppo", "hppo"):
            if _general("paper-5-test", algo=algo):
                print(f"| {LEARNERS[algo]}, 16 rays, one policy on mixed (1.5M steps) | " + ("yes" if shield else "no")
                      + " | " + " | ".join(_seeds(_general(f"{p}-test{tail}", algo=algo)) for p in PAPER) + " |")
    print("\n### Structured families, 500 validation scenarios each: success %; "
          "collision / out of bounds / timeout per 1000\n")
    print("| policy | " + " | ".join(FAMILIES) + " |")
    print("|---|" + "---|" * len(FAMILIES))
    print("| SAC, 16 rays, one policy on mixed | "
          + " | ".join(_seeds(_general(f"{f}-validation")) for f in FAMILIES) + " |")
    for algo in ("ppo", "hppo"):
        if _general("walls-validation", algo=algo):
            print(f"| {LEARNERS[algo]}, 16 rays, one policy on mixed | "
                  + " | ".join(_seeds(_general(f"{f}-validation", algo=algo)) for f in FAMILIES) + " |")
    for run, label in (("ppo-mixed-s0", "flat PPO on mixed, 6 rays (results/curriculum)"),
                       ("ppo-curriculum-s0", "flat PPO, curriculum, 6 rays (results/curriculum)")):
        paths = [ROOT / "results" / "curriculum" / run / "eval" / f"{f}-validation.json" for f in FAMILIES]
        print(f"| {label} | " + " | ".join(_seeds([p]) for p in paths) + " |")
    print("\n### Fixed maps, one flight each (the policies and the maps are deterministic)\n")
    flyers = [*((f"{r}/eval", f"{r}") for r in runs), *((f"{r}/eval-shield", f"{r}, shield") for r in runs),
              *((f"{r}/eval", f"{r}") for r in others),
              ("sac-rays16-paper-5-s0/eval", "SAC 16 rays paper-5 s0"),
              ("sac-rays16-paper-15-s0/eval", "SAC 16 rays paper-15 s0"),
              ("shipped-hppo-paper-5/eval", "shipped H-PPO paper-5"),
              ("shipped-hppo-paper-15/eval", "shipped H-PPO paper-15"), ("planner/eval", "planner")]
    names = sorted({p.stem for folder, _ in flyers for p in (OUT / folder).glob("*.json")
                    if p.stem.startswith(("repo-", "outside-"))})
    print("| map | " + " | ".join(label for _, label in flyers) + " |")
    print("|---|" + "---|" * len(flyers))
    for name in names:
        row = []
        for folder, _ in flyers:
            d = _load(OUT / folder / f"{name}.json")
            if d is None:
                row.append("not run")
                continue
            event = max(d["events"], key=d["events"].get)
            t = d.get("mean_flight_time_s")
            row.append(f"{event} ({t:.0f} s)" if event == "arrival" else event)
        print(f"| {name} | " + " | ".join(row) + " |")
    print()
    for folder, label in flyers:
        for where in ("repo", "outside"):
            ds = [d for n in names if n.startswith(where) and (d := _load(OUT / folder / f"{n}.json")) is not None]
            if ds:
                ok = sum(d["events"].get("arrival", 0) for d in ds)
                print(f"{label}: {ok} of {len(ds)} {where} maps arrived")


if __name__ == "__main__":
    main()
