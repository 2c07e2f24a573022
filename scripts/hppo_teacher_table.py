"""H-PPO with and without the planner teacher, beside flat PPO, with 16 rays, border rays and sin/cos
angles for every level: the table of docs/teacher.md ("H-PPO with only its high level cloned"), at the
paper's budgets, seeds 0-2, the 1,000 test scenarios of each preset. From the records of
scripts/teacher_presets_runs.sh (results/teacher), results/sensing/hppo-rays16-border-sincos (H-PPO
without the teacher) and results/sensing/ablation (flat PPO).

    python scripts/hppo_teacher_table.py
"""

from __future__ import annotations

from sensing_ablation_table import PRESETS, SEEDS, _cell, _record  # the same cells as the ablation table

ROWS = (  # (label, the record of one preset and seed under results/)
    ("H-PPO, no teacher",
     "sensing/hppo-rays16-border-sincos/hppo-rays16-border-sincos-{preset}-paper-s{seed}/eval.json"),
    ("H-PPO, both levels cloned", "teacher/hppo-rays16-border-sincos-{preset}-s{seed}/eval-test.json"),
    ("H-PPO, high level cloned", "teacher/hppo-rays16-border-sincos-high-{preset}-s{seed}/eval-test.json"),
    ("flat PPO, no teacher", "sensing/ablation/ppo-rays16-border-sincos-{preset}-paper-s{seed}/eval.json"),
)
REFERENCE = ROWS[0][1]


def table() -> str:
    """Each cell: success % (mean, 95 % CI over the seeds run), the mean difference from H-PPO without
    the teacher over the same seeds, collisions / exits per 1,000 flights, then each seed's success."""
    lines = ["| run | " + " | ".join(PRESETS) + " |", "|---|" + "---|" * len(PRESETS)]
    for label, pattern in ROWS:
        cells = []
        for preset in PRESETS:
            records = [_record(pattern, preset, s) for s in SEEDS]
            cell = _cell(records, [_record(REFERENCE, preset, s) for s in SEEDS], compare=pattern != REFERENCE)
            per_seed = [f"{100 * r['success_rate']:.1f}" for r in records if r is not None]
            cells.append(cell + (f"; {' / '.join(per_seed)}" if per_seed else ""))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table())
