"""Flat PPO at 10M steps with 16 rays, border rays and sin/cos angles, over the seeds run: the table
of docs/performance.md ("The best flat-PPO inputs at 10M steps, over seeds"), from the records of
scripts/long_budget_runs.sh (results/long-budget/PRESET/), beside the planner's ceiling
(results/planner/ceiling_PRESET.json) and the 10M targets of the docs.

For each preset, reward and way of flying (plain, or behind the default safety shield: SHIELD=recover
of the runs script): the last policy and the policy chosen on the 200 validation scenarios, each flown
on the 1,000 test scenarios; success % as the mean and 95 % CI over seeds (Student t), then each
seed's figure; collisions / exits / timeouts per 1,000 for the last policies.

    python scripts/long_budget_table.py [--png results/long-budget/curves-over-seeds.png]

--png also draws every run's validation curve (success on the 200 validation scenarios every 500k
steps), one panel per preset, each seed a line, beside the preset's target and the planner.

    python scripts/long_budget_table.py --paper-obs

prints instead the grid's two on-policy learners at 10M steps with the paper's observation and reward
(OBS=paper of the runs script, and paper-15's first two runs, ppo-kl-10M and hppo-kl-10M): one row
per run, its validation curve at a few steps, the policy chosen on validation and the last one, each on
the 1,000 test scenarios (Wilson 95 % CI over the episodes where the run kept them); then, per preset and
learner, the same over the seeds run (Student t), beside the grid's runs at the paper's budget
(results/paper-first-tuning/records) and the paper's own figure.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hppo_uav.experiments.paper import PAPER_SUCCESS
from hppo_uav.experiments.targets import cell_stats, fmt_ci
from hppo_uav.stats import mean_ci95

ROOT = Path(__file__).resolve().parent.parent
RECORDS = ROOT / "results" / "long-budget"
PLANNER = ROOT / "results" / "planner"
GRID = ROOT / "results" / "paper" / "records"
PRESETS = ("paper-5", "paper-10", "paper-15")
TARGETS = {"paper-5": 95.0, "paper-10": 90.0, "paper-15": 85.0}
REWARDS = (("the paper's reward", "ppo-rays16-border-sincos-kl-10M"),
           ("aligned reward", "ppo-rays16-border-sincos-aligned-kl-10M"),
           ("aligned reward, R_mot from the distance closed", "ppo-rays16-border-sincos-aligned-gain-kl-10M"))
SEEDS = range(10)


def _load(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):  # not run (yet)
        return None


def _ci(values: list[float]) -> str:
    """The grid's own cell: "mean (lo-hi)" over seeds, the mean alone for one seed."""
    return fmt_ci(*mean_ci95(values))


def _planner(preset: str) -> float:
    """The planner's success % on the preset's test scenarios (nan when its record is missing)."""
    ceiling = _load(PLANNER / f"ceiling_{preset}.json")
    return 100 * ceiling["arrival_flights"] / ceiling["episodes"] if ceiling else float("nan")


def rows(preset: str) -> list[str]:
    planner = _planner(preset)
    lines = []
    for (reward, stem), (flown, suffix) in [(r, f) for r in REWARDS for f in (("plain", ""), ("shield", "-shield"))]:
        last, best, events, commits, seeds = [], [], [], set(), []
        for seed in SEEDS:
            lt = _load(RECORDS / preset / f"{stem}-s{seed}-last-test{suffix}.json")
            bt = _load(RECORDS / preset / f"{stem}-s{seed}-best-test{suffix}.json")
            if lt is None or bt is None:
                continue
            seeds.append(seed)
            last.append(100 * lt["success_rate"])
            best.append(100 * bt["success_rate"])
            events.append(lt["events"])
            commits.add(lt.get("trained_commit", "?")[:7])
        if not seeds:
            continue
        per_1000 = {k: sum(e.get(k, 0) for e in events) / len(events)
                    for k in ("collision", "out_of_bounds", "timeout")}
        mean_last = sum(last) / len(last)
        target = TARGETS[preset]
        lines.append(
            f"| {preset} | {reward} | {flown} | {', '.join(map(str, seeds))}"
            f" | **{_ci(last)}** ({', '.join(f'{v:.1f}' for v in last)})"
            f" | {_ci(best)} ({', '.join(f'{v:.1f}' for v in best)})"
            f" | {per_1000['collision']:.0f} / {per_1000['out_of_bounds']:.0f} / {per_1000['timeout']:.0f}"
            f" | {planner:.1f} | {100 * mean_last / planner:.1f} | {target:.0f}: {mean_last - target:+.1f}"
            f" | {', '.join(sorted(commits))} |")
    return lines


PAPER_OBS = (("ppo", "flat PPO"), ("hppo", "H-PPO"))
CURVE_AT = (0.5e6, 1e6, 2e6, 4e6, 6e6, 8e6, 10e6)
"""The steps (nearest evaluation at or after) whose validation success the --paper-obs table shows."""


def _first_runs_commit(preset: str, name: str) -> str:
    """The commit of paper-15's first 10M runs, from the commit.txt beside them ("NAMES: COMMIT" lines)."""
    try:
        lines = (RECORDS / preset / "commit.txt").read_text().splitlines()
    except OSError:
        return "?"
    return next((line.split(":")[-1].strip() for line in lines if f"{name}.json" in line.split(":")[0].split()), "?")


def _cell(results: list[dict]) -> str:
    """Success % as the grid's cells: over seeds (Student t); one record: the Wilson interval over its episodes."""
    c = cell_stats(results)
    return fmt_ci(c["success_pct"], c["success_lo"], c["success_hi"])


def _events(results: list[dict]) -> str:
    """Collisions / exits / timeouts per 1,000 flights over the records."""
    c = cell_stats(results)
    return " / ".join(f"{c[f'{k}_per_1000']:.0f}" for k in ("collision", "out_of_bounds", "timeout"))


def _test_cell(record: dict | None, success: float | None) -> str:
    if record is None:  # only the success rate was kept
        return "not run" if success is None else f"{100 * success:.1f}"
    return _cell([record])


def paper_obs_rows() -> list[str]:
    lines = []
    for preset in PRESETS:
        for algo, label in PAPER_OBS:
            runs = [(seed, f"{algo}-paper-obs-kl-10M-s{seed}") for seed in SEEDS]
            runs.append((0, f"{algo}-kl-10M"))  # the first runs' name (paper-15, seed 0)
            for seed, stem in runs:
                curve = _load(RECORDS / preset / f"{stem}.json")
                if curve is None:
                    continue
                r = curve[algo]
                evals = r["evals"]
                at = []
                for step in CURVE_AT:
                    e = next((e for e in evals if e["step"] >= step - 1e5), None)
                    at.append(f"{100 * e['success']:.1f}" if e else "-")
                best = r.get("best") or max(evals, key=lambda e: e["success"])
                last_rec = _load(RECORDS / preset / f"{stem}-last-test.json")
                best_rec = _load(RECORDS / preset / f"{stem}-best-test.json")
                events = _events([last_rec]) if last_rec else "not kept"
                commit = (last_rec or {}).get("trained_commit") or r.get("commit") or _first_runs_commit(preset, stem)
                lines.append(
                    f"| {preset} | {label} | {seed} | {' / '.join(at)} | {100 * best['success']:.1f} "
                    f"({best['step'] / 1e6:.1f}M) | **{_test_cell(last_rec, r.get('final_test_success'))}** | "
                    f"{_test_cell(best_rec, r.get('best_test_success'))} | {events} | {commit[:7]} |")
    return lines


def draw(png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # one row of panels per reward, one column per preset; a colour per seed
    fig, axes = plt.subplots(len(REWARDS), len(PRESETS), figsize=(13, 3.2 * len(REWARDS) + 0.8), sharex=True,
                             sharey=True, squeeze=False, constrained_layout=True)
    for row, (reward, stem) in zip(axes, REWARDS, strict=True):
        for ax, preset in zip(row, PRESETS, strict=True):
            runs = 0
            for seed in SEEDS:
                curve = _load(RECORDS / preset / f"{stem}-s{seed}.json")
                if curve is None:
                    continue
                runs += 1
                evals = curve["ppo"]["evals"]
                ax.plot([e["step"] / 1e6 for e in evals], [100 * e["success"] for e in evals],
                        color=f"C{seed}", marker="o", ms=2.5, lw=1, alpha=0.85, label=f"seed {seed}")
            planner = _planner(preset)
            if planner == planner:
                ax.axhline(planner, color="black", lw=0.8, label="planner (test set)")
            ax.axhline(TARGETS[preset], color="grey", lw=0.8, ls="-.", label="target")
            ax.set_title(f"{preset}: {reward}" + ("" if runs else " (not run)"), fontsize=9)
            ax.grid(alpha=0.3)
        row[0].set_ylabel("validation success %\n(200 scenarios)")
    for ax in axes[-1]:
        ax.set_xlabel("env steps (millions)")
    handles = {}
    for ax in axes.flat:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, h)
    fig.legend(list(handles.values()), list(handles.keys()), loc="outside lower center", ncol=len(handles),
               fontsize=8, frameon=False)
    fig.suptitle("Flat PPO, 16 rays + border rays + sin/cos angles, 10M steps: every seed's validation curve",
                 fontsize=10)
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    print(f"wrote {png}")


def paper_obs_seed_rows() -> list[str]:
    """Per preset and learner, the OBS=paper runs that kept their test flights, over the seeds run: the last
    policies and those chosen on validation on the 1,000 test scenarios (mean and Student-t 95 % CI over
    seeds), beside the grid's runs at the paper's budget (the same test scenarios) and the paper's figure."""
    lines = []
    for preset in PRESETS:
        for algo, label in PAPER_OBS:
            stems = [f"{algo}-paper-obs-kl-10M-s{seed}" for seed in SEEDS]
            last = [r for r in (_load(RECORDS / preset / f"{s}-last-test.json") for s in stems) if r]
            best = [r for r in (_load(RECORDS / preset / f"{s}-best-test.json") for s in stems) if r]
            if not last:
                continue
            grid = [r for r in (_load(d / "eval.json") for d in sorted(GRID.glob(f"{algo}-{preset}-paper-s*"))) if r]
            c = cell_stats(last)
            per_seed = ", ".join(f"{100 * r['success_rate']:.1f}" for r in last)
            if grid:
                at_paper = f"{_cell(grid)}; {len(grid)} seeds, {grid[0]['steps'] / 1e3:.0f}k steps"
                gain = f"{c['success_pct'] - cell_stats(grid)['success_pct']:+.1f}"
            else:
                at_paper, gain = "not run", ""
            paper = PAPER_SUCCESS.get(algo, {}).get(preset)
            lines.append(
                f"| {preset} | {label} | {len(last)} | **{_cell(last)}** ({per_seed}) | "
                f"{_cell(best) if best else 'not run'} | {_events(last)} | {at_paper} | {gain} | "
                f"{'' if paper is None else f'{100 * paper:.0f}'} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--png", type=Path, default=None, help="also draw every run's validation curve")
    parser.add_argument("--paper-obs", action="store_true",
                        help="the grid's on-policy learners at 10M steps with the paper's observation and reward")
    args = parser.parse_args()
    if args.paper_obs:
        print("| preset | learner | seed | validation % at " + " / ".join(f"{s / 1e6:g}M" for s in CURVE_AT)
              + " steps | best validation % (at steps) | last policy: test % | chosen on validation: test % "
              "| last: collisions / exits / timeouts per 1,000 | trained at |")
        print("|---" * 9 + "|")
        for line in paper_obs_rows():
            print(line)
        print("\nOver the seeds run (runs that kept their test flights):\n")
        print("| preset | learner | seeds | last policy at 10M: test % (per seed) | chosen on validation: test % "
              "| last: collisions / exits / timeouts per 1,000 | at the paper's budget: test % | 10M last minus "
              "the paper's budget | the paper's % for the learner |")
        print("|---" * 9 + "|")
        for line in paper_obs_seed_rows():
            print(line)
        print("\nSuccess % on the 1,000 test scenarios: mean and 95 % CI over seeds (Student t); one seed: the"
              " Wilson interval over its episodes.")
        return
    print("| preset | reward | flown | seeds | last policy: test % (per seed) | chosen on validation: test % (per seed)"
          " | last: collisions / exits / timeouts per 1,000 | planner % | last as % of the planner"
          " | target: last minus it | trained at |")
    print("|---" * 11 + "|")
    for preset in PRESETS:
        for line in rows(preset):
            print(line)
    print("\nSuccess % on the 1,000 test scenarios of each preset, mean and 95 % CI over the seeds (Student t);"
          " one seed: its figure alone. 'Chosen on validation': the snapshot with the best success on the"
          " 200 validation scenarios evaluated every 500k steps.")
    if args.png is not None:
        draw(args.png)


if __name__ == "__main__":
    main()
