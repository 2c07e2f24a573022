"""The tables of docs/sensing.md's sections "H-PPO at 10M steps with the first tuning's defaults" and
"H-PPO at 10M steps with the shipped recipe at today's defaults", from the records of
results/hppo-tuned-10M and results/hppo-shipped-recipe-10M (scripts/hppo_tuned_10M_runs.sh) and,
beside them, the shipped H-PPO policies (results/sensing/shield) and, for the first, flat PPO with the
same inputs, reward and schedule at 10M steps (results/long-budget, three seeds).

    python scripts/hppo_tuned_10M_table.py                    # the first section's tables
    python scripts/hppo_tuned_10M_table.py --recipe shipped   # the second's
    python scripts/hppo_tuned_10M_table.py --recipe shipped --plot results/hppo-shipped-recipe-10M/training.png
        # and its picture: training success and the low level's entropy against env steps, the shipped
        # runs (results/hppo-ppo/hppo-rich-PRESET-long-s0) beside the retrained ones
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hppo_uav.experiments.targets import cell_stats, fmt_ci

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "hppo-tuned-10M"
SHIPPED_RECIPE = ROOT / "results" / "hppo-shipped-recipe-10M"
PAPER = ("paper-5", "paper-10", "paper-15")
FLYERS = (("general", "shipped general (SAC)"), ("shipped-paper-5", "shipped H-PPO paper-5"),
          ("shipped-paper-10", "shipped H-PPO paper-10"), ("shipped-paper-15", "shipped H-PPO paper-15"),
          ("tuned-paper-5", "tuned H-PPO paper-5"), ("tuned-paper-10", "tuned H-PPO paper-10"),
          ("tuned-paper-15", "tuned H-PPO paper-15"),
          ("tuned-paper-5-no-border", "tuned H-PPO paper-5, no border rays"),
          ("tuned-paper-10-no-border", "tuned H-PPO paper-10, no border rays"),
          ("tuned-paper-15-no-border", "tuned H-PPO paper-15, no border rays"))
"""The map flyers: the folder under results/hppo-tuned-10M/maps and the column's label."""
SHIPPED_RECIPE_FLYERS = (("general", "shipped general (SAC)"), ("shipped-paper-5", "shipped H-PPO paper-5"),
                         ("shipped-paper-10", "shipped H-PPO paper-10"), ("shipped-paper-15", "shipped H-PPO paper-15"),
                         ("today-paper-5", "retrained paper-5"), ("today-paper-10", "retrained paper-10"),
                         ("today-paper-15", "retrained paper-15"), ("today-paper-5-kl", "retrained paper-5, KL target"),
                         ("today-paper-10-kl", "retrained paper-10, KL target"),
                         ("today-paper-15-kl", "retrained paper-15, KL target"))
"""The same for results/hppo-shipped-recipe-10M/maps: the retrained ones are the shipped recipe at today's defaults."""


def _load(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):  # not run, or still being written
        return None


def _cell(paths: list[Path]) -> str:
    """Success % with its 95 % CI (over seeds; one record: Wilson's over its episodes, as the grid's
    tables give it), then collisions / exits / timeouts per 1000."""
    ds = [d for p in paths if (d := _load(p)) is not None]
    if not ds:
        return "not run"
    c = cell_stats(ds)
    seeds = f", {len(ds)} seeds" if len(ds) > 1 else ""
    return (fmt_ci(c["success_pct"], c["success_lo"], c["success_hi"]) + seeds + "; "
            + " / ".join(f"{c[f'{k}_per_1000']:.0f}" for k in ("collision", "out_of_bounds", "timeout")))


def _shipped_row(shield: str) -> str:
    shipped = "test-recover-16" if shield == "yes" else "test-none"
    return (f"| H-PPO, shipped (one seed, 10M steps, rich observation, first defaults) | {shield} | "
            + " | ".join(_cell([ROOT / "results" / "sensing" / "shield" / f"{shipped}-{p}.json"]) for p in PAPER)
            + " |")


def shipped_recipe_table() -> None:
    print("### The 1,000 test scenarios of each preset: success % (95 % CI); collision / out of bounds / "
          "timeout per 1000\n")
    print("| policy | shield | " + " | ".join(PAPER) + " |")
    print("|---|---|---|---|---|")
    for shield, suffix in (("no", ""), ("yes", "-shield")):
        print(f"| **H-PPO, the shipped recipe at today's defaults** (one seed, 10M steps) | {shield} | "
              + " | ".join(f"**{_cell([SHIPPED_RECIPE / 'test' / f'today-{p}{suffix}.json'])}**" for p in PAPER)
              + " |")
        kl = [SHIPPED_RECIPE / "test" / f"today-{p}-kl{suffix}.json" for p in PAPER]
        if any(path.is_file() for path in kl):
            print(f"| H-PPO, the same with the KL-target schedule (one seed, 10M steps) | {shield} | "
                  + " | ".join(_cell([path]) for path in kl) + " |")
        print(_shipped_row(shield))


def training_plot(png: Path) -> None:
    """Success of the training episodes (a moving mean over 50 iterations) and the low level's policy
    entropy against env steps: the shipped runs beside the shipped recipe at today's defaults."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    runs = (("shipped: first defaults (4 epochs, value clipping, value weight 0.5), the rate annealed",
             lambda p: ROOT / "results" / "hppo-ppo" / f"hppo-rich-{p}-long-s0" / "metrics.csv", "tab:blue"),
            ("retrained: today's defaults (10 epochs, no value clipping, value weight 1.0), the rate annealed",
             lambda p: SHIPPED_RECIPE / "policies" / f"{p}-metrics.csv", "tab:red"),
            ("retrained: today's defaults, the KL-target schedule (a constant rate, target_kl 0.02)",
             lambda p: SHIPPED_RECIPE / "policies" / f"{p}-kl-metrics.csv", "tab:green"))
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.2), sharex=True)
    for col, preset in enumerate(PAPER):
        for label, path, colour in runs:
            if not path(preset).is_file():
                continue
            with open(path(preset)) as f:
                rows = list(csv.DictReader(f))
            steps = np.array([float(r["global_step"]) for r in rows]) / 1e6
            success = np.array([float(r["charts/success_rate"] or "nan") for r in rows])
            entropy = np.array([float(r["losses/entropy"]) for r in rows])
            k = 50
            smooth = np.convolve(np.nan_to_num(success), np.ones(k) / k, mode="valid")
            axes[0, col].plot(steps[k - 1:], 100 * smooth, color=colour, label=label)
            axes[1, col].plot(steps, entropy, color=colour, label=label)
        axes[0, col].set_title(preset)
        axes[0, col].set_ylim(0, 100)
        axes[1, col].set_xlabel("env steps (millions)")
    axes[0, 0].set_ylabel("training success % (mean of 50 iterations)")
    axes[1, 0].set_ylabel("low level's policy entropy (nats)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=1, fontsize=9, frameon=False)
    fig.suptitle("H-PPO, the shipped recipe (rich observation, 16 rays), seed 0, 10M steps", fontsize=11)
    fig.tight_layout(rect=(0, 0.11, 1, 1))
    fig.savefig(png, dpi=110)
    print(f"wrote {png}")


def test_table() -> None:
    print("### The 1,000 test scenarios of each preset: success % (95 % CI); collision / out of bounds / "
          "timeout per 1000\n")
    print("| policy | shield | " + " | ".join(PAPER) + " |")
    print("|---|---|---|---|---|")
    flat = "ppo-rays16-border-sincos-aligned-gain-kl-10M-s*-last-test"
    for shield, suffix in (("no", ""), ("yes", "-shield")):
        print(f"| **H-PPO, the first tuning's defaults, flat PPO's best inputs and reward** (one seed, 10M steps) | "
              f"{shield} | "
              + " | ".join(f"**{_cell([OUT / 'test' / f'tuned-{p}{suffix}.json'])}**" for p in PAPER) + " |")
        print(f"| H-PPO, the same without border rays (one seed, 10M steps) | {shield} | "
              + " | ".join(_cell([OUT / "test" / f"tuned-{p}-no-border{suffix}.json"]) for p in PAPER) + " |")
        print(_shipped_row(shield))
        print(f"| flat PPO, the same inputs, reward and schedule (10M steps, mean over seeds) | {shield} | "
              + " | ".join(_cell(sorted((ROOT / "results" / "long-budget" / p).glob(f"{flat}{suffix}.json")))
                           for p in PAPER) + " |")


def maps_table(out: Path = OUT, flyer_labels: tuple[tuple[str, str], ...] = FLYERS) -> None:
    print("\n### Fixed maps, one flight each (the policies and the maps are deterministic)\n")
    flyers = [("planner", "planner")] + [(f"{f}{s}", f"{label}{', shield' if s else ''}")
                                         for f, label in flyer_labels for s in ("", "-shield")]
    flyers = [(f, label) for f, label in flyers if (out / "maps" / f).is_dir()]
    names = sorted({p.stem for f, _ in flyers for p in (out / "maps" / f).glob("*.json")})
    print("| map | " + " | ".join(label for _, label in flyers) + " |")
    print("|---|" + "---|" * len(flyers))
    for name in names:
        row = []
        for f, _ in flyers:
            d = _load(out / "maps" / f / f"{name}.json")
            if d is None:
                row.append("not run")
                continue
            event = max(d["events"], key=d["events"].get)
            row.append(f"{event} ({d['mean_flight_time_s']:.0f} s)" if event == "arrival" else event)
        print(f"| {name} | " + " | ".join(row) + " |")
    print("\n| flyer | repo maps arrived | outside maps arrived |")
    print("|---|---|---|")
    for f, label in flyers:
        cells = []
        for where in ("repo", "outside"):
            ds = [d for n in names if n.startswith(where) and (d := _load(out / "maps" / f / f"{n}.json"))]
            cells.append(f"{sum(d['events'].get('arrival', 0) for d in ds)} of {len(ds)}")
        print(f"| {label} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recipe", choices=("best", "shipped"), default="best",
                        help="best: flat PPO's best inputs (results/hppo-tuned-10M); shipped: the shipped "
                             "policies' recipe at today's defaults (results/hppo-shipped-recipe-10M)")
    parser.add_argument("--plot", type=Path, help="with --recipe shipped: draw the training curves to this PNG")
    args = parser.parse_args()
    if args.plot is not None:
        if args.recipe != "shipped":
            parser.error("--plot draws the shipped recipe's runs: give --recipe shipped")
        training_plot(args.plot)
    elif args.recipe == "shipped":
        shipped_recipe_table()
        maps_table(SHIPPED_RECIPE, SHIPPED_RECIPE_FLYERS)
    else:
        test_table()
        maps_table()
