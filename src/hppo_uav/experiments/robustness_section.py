"""The report's robustness section: every method (the learners' best runs, the two controllers) on
the same first test scenarios at each wind level and at one ray-noise level, flown at report time
and kept per run in ``OUT/robustness/``."""

from __future__ import annotations

import contextlib
import hashlib
import json
from pathlib import Path
from typing import Any

from hppo_uav.experiments.figures import COLORS, REPLAY_METHODS, errorbar, new_figure, no_data, save_figure
from hppo_uav.experiments.grid import NAMES, SCENARIOS, TABLE_ALGOS
from hppo_uav.experiments.results import Collected, best_run, write_csv
from hppo_uav.experiments.targets import (
    fmt_ci,
)
from hppo_uav.files import write_atomic

ROBUSTNESS_WIND_MPS = (0.0, 3.0, 6.0)
"""The robustness section's wind levels (m/s; cruise is 15 m/s)."""
ROBUSTNESS_RAY_NOISE_FRAC = 0.1
"""Its one ray-noise level (Gaussian, as a fraction of the ray's range), in still air."""


def _robustness_of(c: Collected, algo: str, scenario: str) -> tuple[str, str] | None:
    """The run of a method that the robustness section flies, (its folder, its label): for a learner
    its best run as ``best_run`` picks it; None if none finished."""
    if algo in TABLE_ALGOS:
        found = best_run(c, algo, scenario)
        return None if found is None else (found[1], f"{NAMES[algo]} (seed {found[0]['seed']})")
    rs, folders, _ = c.of("tables", algo=algo, scenario=scenario)
    return None if not rs else (folders[0], NAMES[algo])


def _robustness_levels(folder: str, algo: str, scenario: str, episodes: int, cache: Path) -> list[dict[str, Any]]:
    """Success with its 95 % Wilson interval at each wind level and at the ray-noise level, for one run
    on the first ``episodes`` test scenarios; read from ``cache`` when it holds this run's result
    (same eval.json, episodes and levels), else flown and written there."""
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import TEST_SEED_BASE
    from hppo_uav.robustness import sweep, sweep_rows

    key = {"eval_sha256": hashlib.sha256((Path(folder) / "eval.json").read_bytes()).hexdigest(),
           "episodes": episodes, "wind_mps": list(ROBUSTNESS_WIND_MPS), "ray_noise_frac": ROBUSTNESS_RAY_NOISE_FRAC}
    if cache.is_file():
        with contextlib.suppress(OSError, json.JSONDecodeError, KeyError):
            old = json.loads(cache.read_text())
            if old["key"] == key:
                return old["rows"]
    if algo in TABLE_ALGOS:
        from hppo_uav.learners.policy import TrainedPolicy

        policy = TrainedPolicy.load(folder)
        base = policy.world

        def controller(env):
            return policy
    else:
        from hppo_uav.controllers import baseline_controller

        base = ManeuverEnv(scenario).config

        def controller(env):
            return baseline_controller(algo, env)

    def make_env(world):
        return ManeuverEnv(scenario, config=world)

    rows = [{"disturbance": "wind_mps", **r} for r in sweep_rows(
        sweep(make_env, base, controller, "wind_mps", list(ROBUSTNESS_WIND_MPS), episodes, TEST_SEED_BASE))]
    rows += [{"disturbance": "ray_noise_frac", **r} for r in sweep_rows(
        sweep(make_env, base, controller, "ray_noise_frac", [ROBUSTNESS_RAY_NOISE_FRAC], episodes, TEST_SEED_BASE))]
    cache.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(cache, json.dumps({"key": key, "rows": rows}, indent=1).encode())
    return rows


def robustness_tables(c: Collected, out: Path, files: list[Path]) -> list[list[str]]:
    """The robustness section: every method (the learners' best runs, the two controllers) on the
    same first test scenarios at each wind level and at one ray-noise level; per preset a CSV
    (``robustness_PRESET.csv``) and a PNG of success against wind. Each run's levels are kept in
    ``OUT/robustness/NAME.json``, so a report again flies only new runs. Returns the table rows."""
    episodes = c.budget.robustness_episodes
    table = []
    for s in SCENARIOS:
        rows, lines = [], {}
        for algo in REPLAY_METHODS:
            found = _robustness_of(c, algo, s)
            if found is None:
                continue
            folder, label = found
            levels = _robustness_levels(folder, algo, s, episodes, out / "robustness" / f"{Path(folder).name}.json")
            for r in levels:
                rows.append({"algorithm": algo, "run": Path(folder).name, "disturbance": r["disturbance"],
                             "level": r["level"], "episodes": episodes, "success_pct": 100 * r["success_rate"],
                             "success_ci95_lo": 100 * r["success_ci95"][0],
                             "success_ci95_hi": 100 * r["success_ci95"][1],
                             **{f"{e}_pct": 100 * n / episodes for e, n in sorted(r["events"].items())
                                if e != "arrival"}})
            lines[algo] = (label, [r for r in rows if r["algorithm"] == algo])
            cell = {(r["disturbance"], r["level"]): fmt_ci(r["success_pct"], r["success_ci95_lo"],
                                                           r["success_ci95_hi"]) for r in lines[algo][1]}
            table.append([s, label, *(cell[("wind_mps", w)] for w in ROBUSTNESS_WIND_MPS),
                          cell[("ray_noise_frac", ROBUSTNESS_RAY_NOISE_FRAC)]])
        fig = new_figure(6.4, 3.8)
        ax = fig.add_subplot()
        for k, (algo, (label, mine)) in enumerate(lines.items()):
            wind = [r for r in mine if r["disturbance"] == "wind_mps"]
            shift = 0.08 * (k - (len(lines) - 1) / 2)  # side by side, so that equal points do not hide each other
            errorbar(ax, [r["level"] + shift for r in wind], wind, COLORS[algo], label,
                      "o-" if algo in TABLE_ALGOS else "s:")
        if not lines:
            no_data(ax)
        ax.set(title=f"{s}: success against wind, {episodes} test scenarios per level",
               xlabel="wind m/s (the methods drawn a little apart)",
               ylabel="success % (95% CI)", ylim=(0, 102), xticks=list(ROBUSTNESS_WIND_MPS))
        ax.title.set_fontsize(9)
        if lines:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        files.append(save_figure(fig, out / f"robustness_{s}.png"))
        files.append(write_csv(out / f"robustness_{s}.csv", rows))
    return table
