"""The per-preset ablation table of docs/sensing.md ("Each option on every preset"): flat PPO at the
paper's budgets, seeds 0-2, the 1,000 test scenarios of each preset, one option at a time against the
paper's observation and reward, from the records of scripts/sensing_ablation_runs.sh
(results/sensing/ablation), results/sensing/rays6-shield (the base, and the base behind the shield)
and results/sensing/rays16-border-shield.

    python scripts/sensing_ablation_table.py [--png results/sensing/ablation/ablation.png]
"""

from __future__ import annotations

import argparse
import json
import textwrap
from pathlib import Path

from hppo_uav.experiments.targets import cell_stats, fmt_ci
from hppo_uav.stats import mean_ci95

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"
PRESETS = ("paper-5", "paper-10", "paper-15")
SEEDS = (0, 1, 2)
BASE = "sensing/rays6-shield/ppo-{preset}-paper-s{seed}/eval.json"
GAIN = "sensing/aligned-gain/ppo-rays16-border-sincos-aligned-gain-{preset}-paper-s{seed}/eval.json"
ROWS = (  # (label, the record of one preset and seed under results/)
    ("paper's observation and reward (base)", BASE),
    ("16 rays (`rays16`)", "sensing/ablation/ppo-rays16-{preset}-paper-s{seed}/eval.json"),
    ("border rays (`border`)", "sensing/ablation/ppo-border-{preset}-paper-s{seed}/eval.json"),
    ("aligned reward (`aligned`)", "sensing/ablation/ppo-aligned-{preset}-paper-s{seed}/eval.json"),
    ("sin/cos angles (`sincos`)", "sensing/ablation/ppo-sincos-{preset}-paper-s{seed}/eval.json"),
    ("4 stacked frames (`stack4`)", "sensing/ablation/ppo-stack4-{preset}-paper-s{seed}/eval.json"),
    ("closing speed per ray (`closing`)", "sensing/ablation/ppo-closing-{preset}-paper-s{seed}/eval.json"),
    ("a GRU policy (`gru`)", "sensing/ablation/ppo-gru-{preset}-paper-s{seed}/eval.json"),
    ("16 rays + border rays", "sensing/rays16-border-shield/ppo-rays16-border-{preset}-paper-s{seed}/eval.json"),
    ("16 rays + border rays + sin/cos", "sensing/ablation/ppo-rays16-border-sincos-{preset}-paper-s{seed}/eval.json"),
    ("16 rays + border rays + sin/cos + aligned reward",
     "sensing/ablation/ppo-rays16-border-sincos-aligned-{preset}-paper-s{seed}/eval.json"),
    ("16 rays + border rays + sin/cos + aligned reward + R_mot from the distance closed",
     GAIN),
    ("16 rays + border rays + sin/cos + aligned reward + R_mot from the distance closed, a GRU policy",
     "sensing/ablation/ppo-rays16-border-sincos-aligned-gain-gru-{preset}-paper-s{seed}/eval.json"),
    ("16 rays + border rays + sin/cos + aligned reward + R_mot from the distance closed, trained behind the shield, "
     "a veto paid -10",
     "sensing/ablation/ppo-rays16-border-sincos-aligned-gain-shield10-{preset}-paper-s{seed}/eval.json"),
    ("16 rays + border rays + sin/cos + aligned reward + R_mot from the distance closed, trained behind the shield, "
     "a veto paid -50",
     "sensing/ablation/ppo-rays16-border-sincos-aligned-gain-shield50-{preset}-paper-s{seed}/eval.json"),
    ("16 rays + border rays + sin/cos + aligned reward + R_mot from the distance closed, trained behind the shield, "
     "a veto ending the episode with -50",
     "sensing/ablation/ppo-rays16-border-sincos-aligned-gain-shieldend50-{preset}-paper-s{seed}/eval.json"),
    ("16 rays + border rays + sin/cos + aligned reward + R_mot from the distance closed, the 4 nearest tracked "
     "threats", "sensing/ablation/ppo-rays16-border-sincos-aligned-gain-track4-{preset}-paper-s{seed}/eval.json"),
    ("16 rays + border rays, planner teacher", "teacher/ppo-rays16-border-{preset}-s{seed}/eval-test.json"),
    ("base behind the shield", "sensing/rays6-shield/ppo-{preset}-paper-s{seed}/eval-shield-recover.json"),
    ("16 rays + border rays behind the shield",
     "sensing/rays16-border-shield/ppo-rays16-border-{preset}-paper-s{seed}/eval-shield-recover.json"),
    ("16 rays + border rays + sin/cos behind the shield",
     "sensing/ablation/ppo-rays16-border-sincos-{preset}-paper-s{seed}/eval-shield-recover.json"),
    ("the same + aligned reward + R_mot from the distance closed behind the shield",
     GAIN.replace("eval.json", "eval-shield-recover.json")),
    ("the same with the 4 nearest tracked threats, behind the shield",
     "sensing/ablation/ppo-rays16-border-sincos-aligned-gain-track4-{preset}-paper-s{seed}/eval-shield-recover.json"),
    ("the same, trained behind the shield (a veto paid -50), behind the shield",
     "sensing/ablation/ppo-rays16-border-sincos-aligned-gain-shield50-{preset}-paper-s{seed}/eval-shield-recover.json"),
    ("the same, trained behind the shield (a veto ending the episode with -50), behind the shield",
     "sensing/ablation/ppo-rays16-border-sincos-aligned-gain-shieldend50-{preset}-paper-s{seed}/eval-shield-recover.json"),
)


def _record(pattern: str, preset: str, seed: int) -> dict | None:
    try:
        return json.loads((RESULTS / pattern.format(preset=preset, seed=seed)).read_text())
    except (OSError, ValueError):  # not run (yet)
        return None


def _cell(records: list[dict | None], base: list[dict | None], compare: bool) -> str:
    """Success (mean and 95% CI over the seeds run, as ``targets --summarize`` has it), the mean
    difference from the base over the same seeds (``compare``), collisions / exits per 1,000."""
    got = [(r, b) for r, b in zip(records, base, strict=True) if r is not None]
    if not got:
        return "not run"
    c = cell_stats([r for r, _ in got])
    text = fmt_ci(c["success_pct"], c["success_lo"], c["success_hi"])
    diffs = [100 * (r["success_rate"] - b["success_rate"]) for r, b in got if b is not None]
    if compare and diffs:
        text += f" {sum(diffs) / len(diffs):+.1f}"
    return (text + f"; {c['collision_per_1000']:.0f} / {c['out_of_bounds_per_1000']:.0f}"
            + ("" if len(got) == len(SEEDS) else f"; {len(got)} seed{'s' * (len(got) > 1)}"))


def _success(pattern: str, preset: str) -> list[float]:
    return [100 * r["success_rate"] for s in SEEDS if (r := _record(pattern, preset, s)) is not None]


def draw(png: Path) -> None:
    """Success per option and preset: the mean over seeds, its 95% interval and each seed's run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(13, 7), constrained_layout=True)
    width = 0.8 / len(PRESETS)
    for k, preset in enumerate(PRESETS):
        for i, (_, pattern) in enumerate(ROWS):
            values = _success(pattern, preset)
            if not values:
                continue
            mean, lo, hi = mean_ci95(values)
            x = i + (k - (len(PRESETS) - 1) / 2) * width
            ax.bar(x, mean, width * 0.9, color=f"C{k}", alpha=0.75, label=preset if i == 0 else None)
            if hi == hi:
                ax.errorbar(x, mean, yerr=[[mean - lo], [min(hi, 100.0) - mean]], color="black", capsize=2, lw=1)
            ax.plot([x] * len(values), values, "k.", ms=3)
    short = {"R_mot from the distance closed": "R_mot from gain", "aligned reward": "aligned", "border rays": "border",
             "trained behind the shield": "shield-trained", "a veto ending the episode with": "veto ends",
             "a veto paid": "veto", "the 4 nearest tracked threats": "4 tracked threats"}
    labels = []
    for label, _ in ROWS:
        label = label.split(" (`")[0]
        if len(label) > 45:  # the long combinations, shortened for the axis
            for long, abbrev in short.items():
                label = label.replace(long, abbrev)
            label = label.replace("16 rays + border + sin/cos + aligned + R_mot from gain, ",
                                  "the row with R_mot from gain, ")
        labels.append(textwrap.fill(label, 38))
    ax.set_xticks(range(len(ROWS)), labels, rotation=55, ha="right", rotation_mode="anchor", fontsize=8)
    ax.set_ylabel("success on the 1,000 test scenarios, %")
    ax.set_ylim(0, 112)
    ax.set_yticks(range(0, 101, 20))
    ax.grid(axis="y", alpha=0.3)
    ax.legend(ncol=len(PRESETS), loc="upper center", frameon=False)
    ax.set_title("Flat PPO at the paper's budgets: one option at a time (mean over seeds, 95% CI; dots: one run each)",
                 fontsize=10)
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=120)
    print(f"wrote {png}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--png", type=Path, default=None, help="also draw the table as a bar chart")
    args = parser.parse_args()
    head = "| option | " + " | ".join(PRESETS) + " |"
    print(head)
    print("|---" * (len(PRESETS) + 1) + "|")
    base = {p: [_record(BASE, p, s) for s in SEEDS] for p in PRESETS}
    for label, pattern in ROWS:
        cells = [_cell([_record(pattern, p, s) for s in SEEDS], base[p], compare=pattern != BASE) for p in PRESETS]
        print(f"| {label} | " + " | ".join(cells) + " |")
    commits = sorted({r["commit"][:7] for _, pattern in ROWS if pattern.startswith("sensing/ablation/")
                      for p in PRESETS for s in SEEDS if (r := _record(pattern, p, s)) is not None})
    print(f"\nEach cell: success % over seeds 0-2, mean (95% CI, Student t), then the mean difference from the "
          f"base on the same seeds in points, then collisions / exits per 1,000 flights. "
          f"Ablation runs trained at {', '.join(commits) or 'n/a'}.")
    print("\nTrained behind the shield, or with the tracked threats, against the same inputs and reward without "
          "them (the rows '... R_mot from the distance closed', flown the same way; mean difference over the same "
          "seeds, points):\n")
    print(head)
    print("|---" * (len(PRESETS) + 1) + "|")
    for label, pattern in ROWS:
        if "trained behind the shield" in label or "tracked threats" in label:
            ref = GAIN.replace("eval.json", pattern.rsplit("/", 1)[1])
            cells = [_cell([_record(pattern, p, s) for s in SEEDS], [_record(ref, p, s) for s in SEEDS], compare=True)
                     for p in PRESETS]
            print(f"| {label} | " + " | ".join(cells) + " |")
    if args.png is not None:
        draw(args.png)


if __name__ == "__main__":
    main()
