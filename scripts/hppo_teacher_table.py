"""H-PPO with and without the planner teacher, beside flat PPO, with 16 rays, border rays and sin/cos
angles for every level: the table of docs/teacher.md ("H-PPO with only its high level cloned"), at the
paper's budgets, seeds 0-2, the 1,000 test scenarios of each preset. From the records of
scripts/teacher_presets_runs.sh (results/teacher), results/sensing/hppo-rays16-border-sincos (H-PPO
without the teacher) and results/sensing/ablation (flat PPO).

    python scripts/hppo_teacher_table.py
"""

from __future__ import annotations

import json
from pathlib import Path

from hppo_uav.experiments.targets import cell_stats, fmt_ci

RESULTS = Path(__file__).resolve().parent.parent / "results"
PRESETS = ("paper-5", "paper-10", "paper-15")
SEEDS = (0, 1, 2)
ROWS = (  # (label, the record of one preset and seed under results/)
    ("H-PPO, no teacher",
     "sensing/hppo-rays16-border-sincos/hppo-rays16-border-sincos-{preset}-paper-s{seed}/eval.json"),
    ("H-PPO, both levels cloned", "teacher/hppo-rays16-border-sincos-{preset}-s{seed}/eval-test.json"),
    ("H-PPO, high level cloned", "teacher/hppo-rays16-border-sincos-high-{preset}-s{seed}/eval-test.json"),
    ("flat PPO, no teacher", "sensing/ablation/ppo-rays16-border-sincos-{preset}-paper-s{seed}/eval.json"),
)
REFERENCE = "H-PPO, no teacher"


def _record(pattern: str, preset: str, seed: int) -> dict | None:
    try:
        return json.loads((RESULTS / pattern.format(preset=preset, seed=seed)).read_text())
    except (OSError, ValueError):  # not run (yet)
        return None


def table() -> str:
    """Each cell: success % (mean, 95 % CI over the seeds run), the mean difference from H-PPO without
    the teacher over the same seeds, collisions / exits per 1,000 flights, then each seed's success."""
    lines = ["| run | " + " | ".join(PRESETS) + " |", "|---|" + "---|" * len(PRESETS)]
    ref = {p: [_record(dict(ROWS)[REFERENCE], p, s) for s in SEEDS] for p in PRESETS}
    for label, pattern in ROWS:
        cells = []
        for preset in PRESETS:
            got = [(r, b) for s, b in zip(SEEDS, ref[preset], strict=True)
                   if (r := _record(pattern, preset, s)) is not None]
            if not got:
                cells.append("not run")
                continue
            c = cell_stats([r for r, _ in got])
            text = fmt_ci(c["success_pct"], c["success_lo"], c["success_hi"])
            diffs = [100 * (r["success_rate"] - b["success_rate"]) for r, b in got if b is not None]
            if label != REFERENCE and diffs:
                text += f" {sum(diffs) / len(diffs):+.1f}"
            text += f"; {c['collision_per_1000']:.0f} / {c['out_of_bounds_per_1000']:.0f}"
            text += "; " + " / ".join(f"{100 * r['success_rate']:.1f}" for r, _ in got)
            cells.append(text + ("" if len(got) == len(SEEDS) else f" ({len(got)} seed{'s' * (len(got) > 1)})"))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table())
