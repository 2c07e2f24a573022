"""The report: the CSV tables of Tables 3-5, every figure, and ``OUT/REPORT.md`` with the paper's
figures beside ours and where they differ."""

from __future__ import annotations

import csv
import itertools
import math
import os
import platform
import shutil
import subprocess
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from hppo_uav.experiments.figures import (
    REPLAY_METHODS,
    curve_figures,
    flight_figures,
    lr_figure,
    replay_pages,
    speed_figure,
    threats_figure,
)
from hppo_uav.experiments.grid import CURVE_FIGURE, NAMES, SCENARIOS, TABLE_ALGOS, TABLE_NUMBER, duration, unique_runs
from hppo_uav.experiments.paper import (
    PAPER_BEST_LR,
    PAPER_COMPUTE_S,
    PAPER_FINAL_RETURN,
    PAPER_FLIGHT_TIME_S,
    PAPER_RANGE,
    PAPER_SUCCESS,
    PAPER_TEST_EPISODES,
)
from hppo_uav.experiments.results import Collected, cell, collect, fmt_number, write_csv
from hppo_uav.experiments.robustness_section import ROBUSTNESS_RAY_NOISE_FRAC, ROBUSTNESS_WIND_MPS, robustness_tables
from hppo_uav.experiments.targets import (
    EVAL_ALGOS,
    fmt_ci,
)
from hppo_uav.files import write_atomic


def _planner_outcomes(results: list[dict[str, Any]]) -> dict[str, float]:
    """The planner's plans solved / proved unsolvable / not found, for its row of a table (empty
    for other methods and for records of the earlier planner, which did not count them)."""
    outcomes = results[0].get("planner", {}).get("outcomes", {}) if results else {}
    return {f"plans_{o.replace(' ', '_')}": outcomes.get(o, math.nan) for o in ("solved", "unsolvable", "not found")}


def _tables(c: Collected, out: Path, files: list[Path]) -> dict[str, dict[str, dict[str, Any]]]:
    cells: dict[str, dict[str, dict[str, Any]]] = {}
    for s in SCENARIOS:
        planner_rs, _, _ = c.of("tables", algo="planner", scenario=s)
        planner = planner_rs[0] if planner_rs else None
        cells[s] = {}
        rows = []
        for a in (*TABLE_ALGOS, *EVAL_ALGOS):
            rs, folders, n_failed = c.of("tables", algo=a, scenario=s)
            x = cell(rs, planner, folders if a not in EVAL_ALGOS else [])
            x["failed"] = n_failed
            cells[s][a] = x
            paper = PAPER_SUCCESS.get(a, {}).get(s)
            rows.append({"algorithm": a, "seeds": x["seeds"], "failed_runs": n_failed, "steps": x.get("steps", ""),
                         "test_episodes": x.get("test_episodes", ""), "success_pct": x.get("success_pct", math.nan),
                         "success_ci95_lo": x.get("success_lo", math.nan),
                         "success_ci95_hi": x.get("success_hi", math.nan), "ci_over": x.get("ci_over", ""),
                         "paper_success_pct": math.nan if paper is None else 100 * paper,
                         "ours_minus_paper_points": (x.get("success_pct", math.nan) - 100 * paper
                                                     if paper is not None else math.nan),
                         "range_m": x.get("range_m", math.nan),
                         "paper_range_as_printed": PAPER_RANGE.get(a, {}).get(s, math.nan),
                         "flight_time_s": x.get("flight_time_s", math.nan),
                         "paper_flight_time_s": PAPER_FLIGHT_TIME_S.get(a, {}).get(s, math.nan),
                         "decision_ms_per_episode": x.get("decision_ms_per_episode", math.nan),
                         "decision_us_per_step": x.get("decision_us_per_step", math.nan),
                         "paper_computation_time_s": PAPER_COMPUTE_S.get(a, {}).get(s, math.nan),
                         "gap_over_planner_pct": x.get("gap_pct", math.nan),
                         "gap_ci95_lo": x.get("gap_lo", math.nan), "gap_ci95_hi": x.get("gap_hi", math.nan),
                         "collision_per_1000": x.get("collision_per_1000", math.nan),
                         "out_of_bounds_per_1000": x.get("out_of_bounds_per_1000", math.nan),
                         "timeout_per_1000": x.get("timeout_per_1000", math.nan),
                         **_planner_outcomes(rs if a == "planner" else []),
                         "final_return": x.get("final_return", math.nan),
                         "final_return_ci95_lo": x.get("final_return_lo", math.nan),
                         "final_return_ci95_hi": x.get("final_return_hi", math.nan),
                         "paper_final_return": PAPER_FINAL_RETURN.get(s, {}).get(a, math.nan),
                         "trained_at_commits": x.get("commits", "")})
        files.append(write_csv(out / f"table{TABLE_NUMBER[s]}_{s}.csv", rows))
    return cells


def _git_state() -> str:
    from hppo_uav.learners.train import git_commit

    commit = git_commit()
    try:
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, timeout=5, cwd=Path(__file__).resolve().parent).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        dirty = ""
    return commit + (" (with uncommitted changes)" if dirty and commit != "unknown" else "")


def _differences(c: Collected, cells, lr_rows, speed_rows) -> list[str]:
    """Where ours differs from the paper, read off the numbers."""
    lines = []
    for s in SCENARIOS:
        for a in TABLE_ALGOS:
            x, paper = cells[s][a], 100 * PAPER_SUCCESS[a][s]
            if not x["seeds"]:
                lines.append(f"- {s}, {NAMES[a]}: no finished run.")
                continue
            m, lo, hi = x["success_pct"], x["success_lo"], x["success_hi"]
            where = "above" if m > paper else "below"
            inside = ("the paper's value lies inside our 95% interval" if lo == lo and lo <= paper <= hi
                      else "the paper's value lies outside our 95% interval" if lo == lo else "no interval")
            t = x["flight_time_s"]
            time_text = (f"; flight time {t:.0f} s against the paper's {PAPER_FLIGHT_TIME_S[a][s]} s" if t == t
                         else "; no flight arrived")
            lines.append(f"- {s}, {NAMES[a]}: success {m:.1f} % against the paper's {paper:.0f} %, "
                         f"{abs(m - paper):.1f} points {where} ({inside}){time_text}.")
    for s in SCENARIOS:
        if all(cells[s][a]["seeds"] for a in TABLE_ALGOS):
            rank = sorted(TABLE_ALGOS, key=lambda a: -cells[s][a]["success_pct"])
            text = NAMES[rank[0]]
            for prev, a in itertools.pairwise(rank):
                text += (" = " if cells[s][a]["success_pct"] == cells[s][prev]["success_pct"] else " > ") + NAMES[a]
            same = text == "H-PPO > PPO > SAC > DDPG"
            lines.append(f"- {s}, the order by success: ours {text}; the paper's H-PPO > PPO > SAC > DDPG "
                         f"({'the same' if same else 'not the same'}).")
    hp = [cells[s]["hppo"].get("success_pct", math.nan) for s in SCENARIOS]
    if all(v == v for v in hp):
        trend = "falls, as in the paper" if hp[0] > hp[1] > hp[2] else "does not fall steadily, as the paper's does"
        lines.append(f"- H-PPO from 5 to 10 to 15 threats: ours {hp[0]:.1f} / {hp[1]:.1f} / {hp[2]:.1f} %, the "
                     f"paper's 80 / 67 / 58 %: ours {trend}.")
    for s in SCENARIOS:
        for a, paper in PAPER_FINAL_RETURN[s].items():
            f = cells[s][a].get("final_return", math.nan)
            if f == f:
                lines.append(f"- Fig. {CURVE_FIGURE[s]}, {NAMES[a]} on {s}: final training return {f:.1f} against the "
                             f"paper's stated {paper} ({f - paper:+.1f}).")
    done = [r for r in lr_rows if r["seeds"]]
    if done:
        by_return = [r for r in done if r["final_return"] == r["final_return"]]
        best_s = max(done, key=lambda r: r["success_pct"])
        text = f"- Fig. 8: the paper's best learning rate is {PAPER_BEST_LR:g}; ours has the highest test success at "
        text += f"{best_s['value']:g} ({best_s['success_pct']:.1f} %)"
        if by_return:
            best_r = max(by_return, key=lambda r: r["final_return"])
            text += f" and the highest final return at {best_r['value']:g} ({best_r['final_return']:.1f})"
        tried = ", ".join(f"{r['value']:g}" for r in done)
        text += f" (of {tried})."
        lines.append(text)
        failed = [r for r in lr_rows if r["failed_runs"]]
        for r in failed:
            lines.append(f"- Fig. 8: at learning rate {r['value']:g}, {r['failed_runs']} run(s) diverged "
                         "(non-finite loss); they are left out of the mean.")
    done = [r for r in speed_rows if r["seeds"]]
    if len(done) >= 2:
        first, last = done[0], done[-1]
        lines.append(f"- Fig. 15: from {first['value']:g} to {last['value']:g} m/s our H-PPO success goes "
                     f"{first['success_pct']:.1f} -> {last['success_pct']:.1f} % "
                     f"({last['success_pct'] - first['success_pct']:+.1f} points); the paper's text says it "
                     "decreases somewhat, not by much (its figure gives no numbers we can read).")
    b = c.budget
    lines.append(f"- Test episodes: ours {b.episodes} per run on fixed test seeds, the same for every method; the "
                 f"paper's {PAPER_TEST_EPISODES}, seeds not stated.")
    lines.append("- Range: the paper prints 96-263 \"km\" in a 1 km x 0.6 km arena, where the straight line from "
                 "start to target is about 850-1000 m; no unit makes these comparable with ours, so they are shown "
                 "as printed and not compared.")
    lines.append("- Computation time: the paper's 1.6-7.5 s per test is not defined; ours is the controller's wall "
                 "time per episode (ms), a different quantity.")
    lines.append("")
    lines.append("Why they differ, as far as the runs can tell: `docs/reproduce.md` of the project, section \"Why our "
                 "figures differ from the paper's\", which cites the paper budget's report.")
    return lines


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    """A markdown table and the blank line after it."""
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header), *("| " + " | ".join(r) + " |" for r in rows),
            ""]


def report(budget: str, out: str | Path, command: str, backend: str = "local", workers: int = 1,
           wall_s: float | None = None, beside: Sequence[str | Path] = ()) -> list[Path]:
    """Write the CSV files, figures and REPORT.md of the grid's finished runs into ``out``; returns
    the files written (REPORT.md last). ``beside``: other grids' folders, whose success per method and
    preset gets a table beside this grid's, one per folder."""
    out = Path(out)
    state = _git_state()  # before this report rewrites its own files, which may be tracked
    c = collect(budget, out)
    files: list[Path] = []
    cells = _tables(c, out, files)
    curve_figures(c, out, files)
    lr_rows = lr_figure(c, out, files)
    speed_rows = speed_figure(c, out, files)
    threats_figure(cells, out, files)
    flight_notes = flight_figures(c, out, files)
    replay_rows = replay_pages(c, out, files)
    robustness_rows = robustness_tables(c, out, files)
    files.append(write_csv(out / "runs.csv", _run_rows(c)))
    _copy_records(c, out)
    lines = _header(c, command, backend, workers, wall_s, state)
    lines += _table_section(cells)
    for other in beside:
        lines += _beside_section(cells, Path(other), c.budget.episodes)
    lines += ["## Fig. 8: learning rate (H-PPO, both levels, on paper-5)", "", "![Fig. 8](fig08_lr_sweep.png)", "",
              "CSV: [fig08_lr_sweep.csv](fig08_lr_sweep.csv)", ""]
    lines += _md_table(["learning rate", "seeds", "success % (95% CI)", "final training return (95% CI)"],
                       [[f"{r['value']:g}", _seeds(r["seeds"], r["failed_runs"]),
                         fmt_ci(r["success_pct"], r["success_ci95_lo"], r["success_ci95_hi"]),
                         fmt_ci(r["final_return"], r["final_return_ci95_lo"], r["final_return_ci95_hi"])]
                        for r in lr_rows])
    lines += ["## Figs. 9-11: training return per algorithm", "",
              "Each run's `charts/episodic_return` (the world's reward summed over an episode, before scaling; our "
              "learners log the mean over the episodes that ended in an iteration, SB3's the mean of the last 100), "
              "put on a common step grid by linear interpolation; the line is the mean over seeds, the band its 95% "
              "Student-t interval. The paper's x axis is training rounds of 600 steps.", ""]
    lines += [f"![Fig. {CURVE_FIGURE[s]}](fig{CURVE_FIGURE[s]:02d}_reward_{s}.png)\n" for s in SCENARIOS]
    lines += ["CSV: [fig09-11_reward_curves.csv](fig09-11_reward_curves.csv)", "",
              "## Fig. 12: success against the number of threats", "", "![Fig. 12](fig12_success_vs_threats.png)",
              "", "CSV: [fig12_success_vs_threats.csv](fig12_success_vs_threats.csv)", "",
              "## Figs. 13-14: flights of the best H-PPO run of each preset", ""]
    lines += [f"- {n}" for n in flight_notes]
    lines.append("")
    lines += [f"![Fig. 13, {s}](fig13_{s}.png) ![Fig. 14, {s}](fig14_{s}.gif)\n" for s in SCENARIOS
              if (out / f"fig13_{s}.png").exists()]
    lines += ["## Replays: each method's flight on the same test scenario", "",
              "Interactive pages (open in a browser; self-contained, no network): the best run of each method "
              "(by test success) and the two controllers fly the test episode of Figs. 13-14; each link opens the "
              "preset's page focused on that method's flight (its rays, sub-goals, reward terms). Made by this "
              "report; one flight is made with `hppo-uav replay RUN --scenario PRESET --seed EPISODE "
              "--compare planner,reactive --out flight.html` (docs/replay.md).", ""]
    lines += _md_table(["preset", "test episode", *(NAMES[a] for a in REPLAY_METHODS)], replay_rows)
    lines += ["## Robustness: each method in wind and with noisy rays", "",
              f"The best run of each learner (by test success) and the two controllers, each on the same first "
              f"{c.budget.robustness_episodes} test scenarios of the tables at each level; one disturbance at a time, "
              "all others off (the runs were trained and tested without any). Wind: a constant wind of that speed, "
              f"its direction drawn per episode (cruise is 15 m/s); ray noise: Gaussian, standard deviation "
              f"{ROBUSTNESS_RAY_NOISE_FRAC:g} of the true range, on each ray that sees a threat, "
              "in still air. Success % with its 95% Wilson interval over the episodes; what each disturbance "
              "models: docs/robustness.md. One method's sweep is made with `hppo-uav evaluate RUN --sweep "
              f"wind_mps={','.join(f'{w:g}' for w in ROBUSTNESS_WIND_MPS)} --episodes "
              f"{c.budget.robustness_episodes}`.", ""]
    lines += [f"![Robustness, {s}](robustness_{s}.png)\n" for s in SCENARIOS]
    lines += ["CSV: " + ", ".join(f"[robustness_{s}.csv](robustness_{s}.csv)" for s in SCENARIOS), ""]
    lines += _md_table(["preset", "method", *(f"wind {w:g} m/s" for w in ROBUSTNESS_WIND_MPS),
                        f"ray noise {ROBUSTNESS_RAY_NOISE_FRAC:g}"], robustness_rows)
    lines += ["## Fig. 15: success against the maximum speed (H-PPO on paper-5)", "",
              "![Fig. 15](fig15_success_vs_speed.png)", "",
              "CSV: [fig15_success_vs_speed.csv](fig15_success_vs_speed.csv)", ""]
    lines += _md_table(["max speed m/s", "seeds", "success % (95% CI)", "range m", "flight time s"],
                       [[f"{r['value']:g}", _seeds(r["seeds"], r["failed_runs"]),
                         fmt_ci(r["success_pct"], r["success_ci95_lo"], r["success_ci95_hi"]),
                         fmt_number(r["range_m"], 0), fmt_number(r["flight_time_s"], 0)] for r in speed_rows])
    lines += ["## Where we differ from the paper", "", *_differences(c, cells, lr_rows, speed_rows), ""]
    if c.missing or c.failed:
        lines += ["## Runs not in these numbers", ""]
        lines += [f"- {Path(d).name}: diverged ({f.get('error', '')})" for d, f in c.failed.items()]
        if c.missing:
            lines.append(f"- not finished yet: {', '.join(c.missing)}")
        lines.append("")
    lines += ["## Files", "", "Every run of the grid is listed in [runs.csv](runs.csv); each run's folder is "
              "`runs/NAME/`, and `records/NAME/` keeps its `eval.json`, `config.json` and `metrics.csv` alone "
              "(small enough to keep in git).", ""]
    lines += [f"- [{p.name}]({p.name})" for p in files]
    path = out / "REPORT.md"
    write_atomic(path, ("\n".join(lines) + "\n").encode())
    return [*files, path]


def _beside_section(cells: dict[str, dict[str, dict[str, Any]]], beside: Path, c_episodes: int) -> list[str]:
    """Success per method and preset in this grid beside another grid's (its table CSVs), e.g. the
    first grid, trained with the first (untuned) defaults."""
    lines = [f"## This grid beside the grid in `{beside}`", ""]
    head = (beside / "REPORT.md").read_text().splitlines()[:8] if (beside / "REPORT.md").is_file() else []
    made = next((x[2:] for x in head if x.startswith("- commit: ")), "commit: not stated")
    lines += [f"Its report says {made}. Success % on the same {c_episodes:,} test scenarios, mean over seeds "
              "with the 95% interval; its figures are in its own REPORT.md.", ""]
    rows = []
    for s in SCENARIOS:
        path = beside / f"table{TABLE_NUMBER[s]}_{s}.csv"
        theirs = {}
        if path.is_file():
            with path.open(newline="") as f:
                theirs = {r["algorithm"]: r for r in csv.DictReader(f)}
        for a in (*TABLE_ALGOS, *EVAL_ALGOS):
            x, t = cells[s][a], theirs.get(a)
            now = fmt_ci(x["success_pct"], x["success_lo"], x["success_hi"]) if x["seeds"] else "not run"
            then = "" if t is None or not t.get("success_pct") else fmt_ci(
                float(t["success_pct"]), float(t["success_ci95_lo"] or "nan"), float(t["success_ci95_hi"] or "nan"))
            rows.append([s, NAMES[a], _seeds(x["seeds"], x["failed"]) if x["seeds"] else "0", now,
                         t.get("seeds", "") if t else "", then])
    lines += _md_table(["preset", "method", "seeds", "success % here", "seeds there", "success % there"], rows)
    return lines


def _seeds(n: int, failed: int) -> str:
    return str(n) + (f" (+{failed} diverged)" if failed else "")


def _header(c: Collected, command: str, backend: str, workers: int, wall_s: float | None,
            state: str) -> list[str]:
    import torch

    b = c.budget
    took = f"; this invocation took {duration(wall_s)}" if wall_s is not None else ""
    lines = [f"# Reproduction of Wang et al. 2025 (Processes 13(2), 357), budget `{b.name}`", "",
             f"Generated by `{command}`; do not edit by hand, run the command again (finished runs are kept).", "",
             f"- commit: {state}",
             f"- machine: {platform.node()}, {os.cpu_count()} cores, {platform.platform()}, Python "
             f"{platform.python_version()}, torch {torch.__version__}",
             f"- date: {datetime.now(UTC):%Y-%m-%d %H:%M} UTC; backend {backend}, {workers} "
             f"worker{'s' * (workers != 1)}{took}",
             f"- runs: {len(c.results)} done, {len(c.failed)} diverged, {len(c.missing)} not finished, of "
             f"{len(unique_runs(c.jobs))}; training time of the finished runs, summed: "
             f"{duration(sum(r.get('train_s', 0.0) for r in c.results.values()))}",
             f"- budget: {', '.join(f'{s} {b.steps[s]:,} steps' for s in SCENARIOS)}; seeds "
             f"{list(b.on_policy_seeds)} for H-PPO and PPO, {list(b.off_policy_seeds)} for SAC and DDPG, "
             f"{list(b.sweep_seeds)} per sweep value; every run tested on the same {b.episodes} held-out scenarios "
             f"(test seeds 2^32 .. 2^32 + {b.episodes - 1}; training layouts are drawn from 32-bit seeds, so "
             "never one of these)",
             "- success: mean over seeds with its 95% Student-t interval (one run: the 95% Wilson interval over "
             "its test episodes); range and flight time: of the flights that arrived; gap: how much longer the path "
             "is than the planner's, on the test scenarios both arrived in where the planner's path came from its "
             "near-optimal first search", ""]
    if b.name == "smoke":
        lines += ["> **Smoke budget**: a few thousand steps per run and a handful of test episodes. It checks that "
                  "every table and figure is made; its numbers say nothing about the methods.", ""]
    return lines


def _table_section(cells: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    from hppo_uav.world.scenario import load_scenario

    header = ["method", "seeds", "steps", "success % (95% CI)", "paper %", "range m", "paper range (as printed)",
              "flight time s", "paper s", "decision ms / episode", "paper computation s",
              "path over the planner's % (95% CI)", "final training return", "made at commit"]
    lines = ["## Tables 3-5: every method on the same test scenarios", "",
             "The last column names the commit each row's records name (the commit that trained the runs; "
             "for the planner and the reactive controller, the one that tested them). \"not recorded\": a record "
             "carried over from an earlier grid, made before records named their commit.", ""]
    for s in SCENARIOS:
        spec = load_scenario(s)
        n = TABLE_NUMBER[s]
        lines += [f"### Table {n}: {s} ({spec.n_static} static threats, {spec.n_moving} moving)", "",
                  f"CSV: [table{n}_{s}.csv](table{n}_{s}.csv)", ""]
        rows = []
        for a in (*TABLE_ALGOS, *EVAL_ALGOS):
            x = cells[s][a]
            paper = PAPER_SUCCESS.get(a, {}).get(s)
            row = [NAMES[a], _seeds(x["seeds"], x["failed"])] + [""] * (len(header) - 2)
            row[4] = "" if paper is None else f"{100 * paper:.0f}"
            row[6] = str(PAPER_RANGE.get(a, {}).get(s, ""))
            row[8] = str(PAPER_FLIGHT_TIME_S.get(a, {}).get(s, ""))
            row[10] = str(PAPER_COMPUTE_S.get(a, {}).get(s, ""))
            if x["seeds"]:
                row[2] = f"{x['steps']:,}" if a not in EVAL_ALGOS else ""
                row[3] = fmt_ci(x["success_pct"], x["success_lo"], x["success_hi"])
                row[5] = fmt_number(x["range_m"], 0)
                row[7] = fmt_number(x["flight_time_s"], 0)
                row[9] = fmt_number(x["decision_ms_per_episode"], 1)
                row[11] = fmt_ci(x["gap_pct"], x["gap_lo"], x["gap_hi"])
                row[12] = fmt_number(x["final_return"], 1)
                row[13] = x.get("commits", "")
            if a in PAPER_FINAL_RETURN[s]:
                row[12] += f" (paper {PAPER_FINAL_RETURN[s][a]})"
            rows.append(row)
        lines += _md_table(header, rows)
    return lines


def _run_rows(c: Collected) -> list[dict[str, Any]]:
    rows = []
    for job in unique_runs(c.jobs):
        r = c.results.get(job.dir)
        rows.append({"name": job.name, "algorithm": job.algo, "scenario": job.scenario, "seed": job.seed,
                     "tag": job.tag, "settings": " ".join(job.sets), "steps": r["steps"] if r else "",
                     "test_episodes": r["episodes"] if r else "", "success_pct": 100 * r["success_rate"] if r else "",
                     "train_s": r.get("train_s", "") if r else "",
                     "status": "done" if r else ("diverged" if job.dir in c.failed else "not finished")})
    return rows


def _copy_records(c: Collected, out: Path) -> None:
    for job in unique_runs(c.jobs):
        src = Path(job.dir)
        if job.dir not in c.results and job.dir not in c.failed:
            continue
        for name in ("eval.json", "failed.json", "config.json", "metrics.csv"):
            if (src / name).is_file():
                (out / "records" / src.name).mkdir(parents=True, exist_ok=True)
                shutil.copy2(src / name, out / "records" / src.name / name)
