"""The report's figures: the training curves (Figs. 9-11), the learning-rate and speed sweeps
(Figs. 8 and 15), success against the number of threats (Fig. 12), the flights of Figs. 13-14 and
the replay pages; each with the CSV of its numbers."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from hppo_uav.experiments.grid import CURVE_FIGURE, NAMES, SCENARIOS, SWEEP_SCENARIO, TABLE_ALGOS, THREATS
from hppo_uav.experiments.paper import PAPER_BEST_LR, PAPER_FINAL_RETURN, PAPER_SUCCESS
from hppo_uav.experiments.results import Collected, band, best_run, cell, shown_episode, write_csv
from hppo_uav.experiments.targets import (
    EVAL_ALGOS,
)
from hppo_uav.files import atomic_path


def new_figure(width: float = 6.4, height: float = 4.2):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path: Path) -> Path:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


COLORS = {"hppo": "tab:red", "ppo": "tab:blue", "sac": "tab:green", "ddpg": "tab:orange", "planner": "0.3",
          "reactive": "0.6"}


def _plot_band(ax, b: dict[str, list[float]], label: str, color: str | None = None) -> None:
    import numpy as np

    if not b["step"]:
        return
    x = np.array(b["step"])
    (line,) = ax.plot(x, b["mean"], label=label, color=color, lw=1.6)
    lo, hi = np.array(b["lo"], float), np.array(b["hi"], float)
    ok = np.isfinite(lo) & np.isfinite(hi)
    if ok.any():
        ax.fill_between(x[ok], lo[ok], hi[ok], color=line.get_color(), alpha=0.2, lw=0)


def no_data(ax, text: str = "no finished runs yet") -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.4")


def curve_figures(c: Collected, out: Path, files: list[Path]) -> None:
    rows = []
    for s in SCENARIOS:
        fig = new_figure()
        ax = fig.add_subplot()
        drawn = False
        for a in TABLE_ALGOS:
            _, folders, _ = c.of("tables", algo=a, scenario=s)
            b = band(folders)
            _plot_band(ax, b, f"{NAMES[a]} (n = {len(folders)})", COLORS[a])
            drawn |= bool(b["step"])
            rows += [{"scenario": s, "algorithm": a, "step": round(st), "mean_return": m, "ci95_lo": lo,
                      "ci95_hi": hi, "seeds": n}
                     for st, m, lo, hi, n in zip(b["step"], b["mean"], b["lo"], b["hi"], b["seeds"], strict=True)]
            paper = PAPER_FINAL_RETURN.get(s, {}).get(a)
            if paper is not None and b["step"]:
                ax.plot([0.8 * b["step"][-1], b["step"][-1]], [paper, paper], ls="--", color=COLORS[a], lw=1.2)
        if not drawn:
            no_data(ax)
        ax.set(title=f"Fig. {CURVE_FIGURE[s]}: training return on {s} (dashed: the paper's stated final value)",
               xlabel="environment steps", ylabel="episodic return (mean, 95% band over seeds)")
        ax.title.set_fontsize(9)
        if drawn:
            ax.legend(fontsize=8)
        files.append(save_figure(fig, out / f"fig{CURVE_FIGURE[s]:02d}_reward_{s}.png"))
    files.append(write_csv(out / "fig09-11_reward_curves.csv", rows))


def _sweep(c: Collected, experiment: str, values: tuple[float, ...]) -> list[dict[str, Any]]:
    rows = []
    for v in values:
        rs, folders, n_failed = c.of(experiment, value=v)
        x = cell(rs, None, folders)
        rows.append({"value": v, "seeds": x["seeds"], "failed_runs": n_failed,
                     "success_pct": x.get("success_pct", math.nan), "success_ci95_lo": x.get("success_lo", math.nan),
                     "success_ci95_hi": x.get("success_hi", math.nan), "ci_over": x.get("ci_over", ""),
                     "range_m": x.get("range_m", math.nan), "flight_time_s": x.get("flight_time_s", math.nan),
                     "final_return": x.get("final_return", math.nan),
                     "final_return_ci95_lo": x.get("final_return_lo", math.nan),
                     "final_return_ci95_hi": x.get("final_return_hi", math.nan), "folders": folders})
    return rows


def errorbar(ax, xs, rows, color: str, label: str, fmt: str = "o-") -> None:
    import numpy as np

    m = np.array([r["success_pct"] for r in rows], float)
    lo = np.array([r["success_ci95_lo"] for r in rows], float)
    hi = np.array([r["success_ci95_hi"] for r in rows], float)
    # clipped at 0: at 100 % the Wilson bound can fall a rounding error below the mean
    err = np.clip(np.vstack([np.nan_to_num(m - lo), np.nan_to_num(hi - m)]), 0.0, None)
    ax.errorbar(xs, m, yerr=err, fmt=fmt, color=color, capsize=3, label=label)


def _csv_fields(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if k not in ("value", "folders")}


def lr_figure(c: Collected, out: Path, files: list[Path]) -> list[dict[str, Any]]:
    rows = _sweep(c, "lr_sweep", c.budget.learning_rates)
    fig = new_figure(10.0, 4.0)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    drawn = False
    for r in rows:
        b = band(r["folders"])
        _plot_band(ax1, b, f"lr {r['value']:g} (n = {r['seeds']})")
        drawn |= bool(b["step"])
    if drawn:
        ax1.legend(fontsize=8)
    else:
        no_data(ax1)
    ax1.set(title=f"Fig. 8: H-PPO training return on {SWEEP_SCENARIO} by learning rate",
            xlabel="environment steps", ylabel="episodic return (mean, 95% band)")
    done = [r for r in rows if r["seeds"]]
    if done:
        errorbar(ax2, [r["value"] for r in done], done, COLORS["hppo"], "ours (95% CI)")
        ax2.set_xscale("log")
    else:
        no_data(ax2)
    ax2.axvline(PAPER_BEST_LR, ls="--", color="0.4", label=f"paper's best ({PAPER_BEST_LR:g})")
    ax2.set(title="success on the test scenarios", xlabel="learning rate (both levels)", ylabel="success %")
    ax2.legend(fontsize=8)
    for ax in (ax1, ax2):
        ax.title.set_fontsize(9)
    files.append(save_figure(fig, out / "fig08_lr_sweep.png"))
    files.append(write_csv(out / "fig08_lr_sweep.csv",
                            [{"learning_rate": r["value"], **_csv_fields(r), "paper_best_learning_rate": PAPER_BEST_LR}
                             for r in rows]))
    return rows


def speed_figure(c: Collected, out: Path, files: list[Path]) -> list[dict[str, Any]]:
    rows = _sweep(c, "speed_sweep", c.budget.max_speeds_mps)
    fig = new_figure()
    ax = fig.add_subplot()
    done = [r for r in rows if r["seeds"]]
    if done:
        errorbar(ax, [r["value"] for r in done], done, COLORS["hppo"], "H-PPO, ours (95% CI)")
        ax.legend(fontsize=8)
    else:
        no_data(ax)
    ax.set(title=f"Fig. 15: success against maximum speed, H-PPO on {SWEEP_SCENARIO}\n(the paper gives this "
                 "figure without numbers: 'decreases somewhat, not by much')",
           xlabel="maximum speed (m/s)", ylabel="success % on the test scenarios", ylim=(0, 100))
    ax.title.set_fontsize(9)
    files.append(save_figure(fig, out / "fig15_success_vs_speed.png"))
    files.append(write_csv(out / "fig15_success_vs_speed.csv",
                            [{"max_speed_mps": r["value"], **_csv_fields(r)} for r in rows]))
    return rows


def threats_figure(cells: dict[str, dict[str, dict[str, Any]]], out: Path, files: list[Path]) -> None:
    fig = new_figure(8.4, 4.4)
    ax = fig.add_subplot()
    xs = [THREATS[s] for s in SCENARIOS]
    rows = []
    for a in (*TABLE_ALGOS, *EVAL_ALGOS):
        ours = [{"success_pct": cells[s][a].get("success_pct", math.nan),
                 "success_ci95_lo": cells[s][a].get("success_lo", math.nan),
                 "success_ci95_hi": cells[s][a].get("success_hi", math.nan)} for s in SCENARIOS]
        errorbar(ax, xs, ours, COLORS[a], f"{NAMES[a]}, ours", "o-" if a in TABLE_ALGOS else "s:")
        if a in PAPER_SUCCESS:
            ax.plot(xs, [100 * PAPER_SUCCESS[a][s] for s in SCENARIOS], "x--", color=COLORS[a], alpha=0.7,
                    label=f"{NAMES[a]}, paper")
        for s, o in zip(SCENARIOS, ours, strict=True):
            paper = PAPER_SUCCESS.get(a, {}).get(s)
            rows.append({"threats": THREATS[s], "scenario": s, "algorithm": a, **o,
                         "paper_success_pct": math.nan if paper is None else 100 * paper})
    ax.set(title="Fig. 12: success against the number of threats (crosses, dashed: the paper)",
           xlabel="threats", ylabel="success % on the test scenarios", ylim=(0, 100), xticks=xs)
    ax.title.set_fontsize(9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    files.append(save_figure(fig, out / "fig12_success_vs_threats.png"))
    files.append(write_csv(out / "fig12_success_vs_threats.csv", rows))


def flight_figures(c: Collected, out: Path, files: list[Path]) -> list[str]:
    """Figs. 13-14: the first test flight that arrives, of the best H-PPO run of each preset."""
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import TEST_SEED_BASE
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.rollout import fly
    from hppo_uav.viz.render import save_gif, save_png

    notes = []
    for s in SCENARIOS:
        found = best_run(c, "hppo", s)
        png, gif = out / f"fig13_{s}.png", out / f"fig14_{s}.gif"
        if found is None:
            notes.append(f"{s}: no finished H-PPO run")
            for p in (png, gif):
                p.unlink(missing_ok=True)
            continue
        result, folder, n = found
        j = shown_episode(c, s)
        policy = TrainedPolicy.load(folder)
        flight = fly(ManeuverEnv(s, config=policy.world), policy, seed=TEST_SEED_BASE + j)
        files += [save_png(flight, png), save_gif(flight, gif)]
        notes.append(f"{s}: seed {result['seed']} (the best of {n} by success), test episode {j} "
                     f"(test seed 2^32 + {j}): {flight.event} after {flight.flight_time_s:.0f} s, "
                     f"{flight.path_length_m:.0f} m")
    return notes


REPLAY_METHODS = (*TABLE_ALGOS, "planner", "reactive")
"""The methods of each preset's replay page, in the order of its flights."""


def replay_pages(c: Collected, out: Path, files: list[Path]) -> list[list[str]]:
    """One replay page per preset (``replay_PRESET.html``): the best finished run of each method
    and the two controllers, on the test episode of Figs. 13-14. Returns the report's table rows,
    one link per method and preset (``#focus=N`` opens the page focused on that method's flight)."""
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.replays import Flyer, fly_replay, write_page

    rows = []
    for s in SCENARIOS:
        j = shown_episode(c, s)
        entries, cells = [], []
        for algo in REPLAY_METHODS:
            if algo in TABLE_ALGOS:
                found = best_run(c, algo, s)
                if found is None:
                    cells.append("no finished run")
                    continue
                flyer = Flyer(algo, f"{NAMES[algo]} (seed {found[0]['seed']})", TrainedPolicy.load(found[1]))
            else:
                flyer = Flyer(algo, NAMES[algo])
            entries.append(fly_replay(flyer, s, j))
            f = entries[-1].flight
            cells.append(f"[{f.event.replace('_', ' ')}, {f.flight_time_s:.0f} s](replay_{s}.html#focus="
                         f"{len(entries) - 1})")
        page = write_page(entries, s, j, out / f"replay_{s}.html")
        files.append(page)
        rows.append([s, str(j), *cells])
    return rows
