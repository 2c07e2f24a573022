"""``hppo-uav reproduce``: the grid, the smoke budget end to end, resuming, the two backends giving
the same results, and one-line errors with nothing written."""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import pytest
from PIL import Image

from hppo_uav.cli import main
from hppo_uav.errors import UserError
from hppo_uav.experiments import figures, results, robustness_section, runner, targets
from hppo_uav.experiments import grid as grid_
from hppo_uav.learners.train import git_commit

TIMING = ("train_s", "eval_s", "decision_us_per_step", "decision_ms_per_episode")
"""Wall-clock fields of eval.json: everything else must not depend on where a run ran."""


def _measured(folder: Path) -> dict:
    data = json.loads((folder / "eval.json").read_text())
    return {k: v for k, v in data.items() if k not in TIMING}


# -- the grid --------------------------------------------------------------------------------------

def test_paper_grid_has_the_issue_statistics(tmp_path):
    jobs = grid_.grid("paper", tmp_path)
    runs = grid_.unique_runs(jobs)
    tables = [j for j in jobs if j.experiment == "tables"]
    for algo, seeds in (("hppo", 5), ("ppo", 5), ("sac", 3), ("ddpg", 3)):
        for s in grid_.SCENARIOS:
            mine = [j for j in tables if j.algo == algo and j.scenario == s]
            assert sorted(j.seed for j in mine) == list(range(seeds))
            assert {j.steps for j in mine} == {targets.BUDGETS["paper"][s]}
    assert {j.episodes for j in jobs} == {1000}, "every method on the same 1,000 test scenarios"
    assert {(j.algo, j.scenario) for j in tables if j.algo in ("planner", "reactive")} == {
        (a, s) for a in ("planner", "reactive") for s in grid_.SCENARIOS}
    lr = [j for j in jobs if j.experiment == "lr_sweep"]
    assert sorted({j.value for j in lr}) == sorted(grid_.LEARNING_RATES) and len(lr) == 12
    assert all(f"low.learning_rate={j.value:g}" in j.sets and f"high.learning_rate={j.value:g}" in j.sets
               for j in lr)
    speed = [j for j in jobs if j.experiment == "speed_sweep"]
    assert sorted({j.value for j in speed}) == [10.0, 15.0, 20.0, 25.0] and len(speed) == 12
    # 15 m/s is the world's default: those are the tables' H-PPO runs, not new ones.
    default = {j.dir for j in speed if j.value == 15.0}
    assert default <= {j.dir for j in tables} and not any("max_speed" in x for j in speed if j.value == 15.0
                                                             for x in j.sets)
    assert len(runs) == 6 + 2 * 15 + 2 * 9 + 12 + 9
    assert len({j.name for j in runs}) == len(runs), "one folder per distinct run"
    assert all(Path(j.dir).parent == tmp_path / "runs" for j in runs)
    assert all(j.threads == 1 for j in runs)
    # The names are stable: the same grid, built again, names the same folders (reruns find them).
    assert [j.dir for j in grid_.grid("paper", tmp_path)] == [j.dir for j in jobs]
    assert {j.name for j in runs} >= {"hppo-paper-5-paper-s0", "planner-paper-5", "hppo-lr0.001-paper-5-paper-s2",
                                         "hppo-vmax25-paper-5-paper-s1"}


def test_reward_band_interpolates_seeds_on_one_grid(tmp_path):
    for seed, values in enumerate(([0.0, 10.0, 20.0], [10.0, 20.0, 30.0])):
        folder = tmp_path / f"s{seed}"
        folder.mkdir()
        rows = ["global_step,charts/episodic_return", *(f"{100 * (j + 1)},{v}" for j, v in enumerate(values))]
        (folder / "metrics.csv").write_text("\n".join([*rows, "400,nan"]) + "\n")
    band = results.band([str(tmp_path / "s0"), str(tmp_path / "s1")], points=3)
    assert band["step"] == [100.0, 200.0, 300.0]
    assert band["mean"] == pytest.approx([5.0, 15.0, 25.0])
    assert all(lo < m < hi for m, lo, hi in zip(band["mean"], band["lo"], band["hi"], strict=True))
    assert results.final_return(tmp_path / "s1") == pytest.approx(30.0)


def test_a_diverged_run_is_recorded_and_not_run_again(tmp_path, monkeypatch):
    from hppo_uav.learners.ppo import NonFiniteError

    def diverge(job):
        raise NonFiniteError("loss became non-finite")

    monkeypatch.setattr(runner, "run_one", diverge)
    job = grid_.make_job("hppo", "paper-5", 0, "smoke", 512, 3, tmp_path / "runs", ["low.learning_rate=0.1"], "lr0.1")
    assert not grid_.finished(job)
    outcome = runner.work(job)
    assert outcome["error"].startswith("diverged") and outcome["result"] is None
    assert json.loads((Path(job.dir) / "failed.json").read_text())["kind"] == "diverged"
    assert grid_.finished(job)
    monkeypatch.setattr(runner, "run_one", lambda job: 1 / 0)
    other = grid_.make_job("ppo", "paper-5", 0, "smoke", 512, 3, tmp_path / "runs")
    assert runner.work(other)["error"].startswith("ZeroDivisionError") and not grid_.finished(other), "tried again"


def test_a_result_on_other_test_episodes_is_refused(tmp_path):
    job = grid_.make_job("hppo", "paper-5", 0, "smoke", 512, 10, tmp_path / "runs")
    Path(job.dir).mkdir(parents=True)
    (Path(job.dir) / "eval.json").write_text(json.dumps({"episodes": 5, "per_episode": {"event": []}}))
    with pytest.raises(UserError, match="tested on 5 episodes, this grid tests on 10"):
        grid_.finished(job)


# -- the smoke budget, end to end ----------------------------------------------------------------

@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "results"
    t0 = time.perf_counter()
    assert main(["reproduce", "--budget", "smoke", "--out", str(out), "--workers", "2", "--quiet"]) == 0
    return out, time.perf_counter() - t0


EXPECTED = ["REPORT.md", "runs.csv", "table3_paper-5.csv", "table4_paper-10.csv", "table5_paper-15.csv",
            "fig08_lr_sweep.png", "fig08_lr_sweep.csv", "fig09_reward_paper-5.png", "fig10_reward_paper-10.png",
            "fig11_reward_paper-15.png", "fig09-11_reward_curves.csv", "fig12_success_vs_threats.png",
            "fig12_success_vs_threats.csv", "fig15_success_vs_speed.png", "fig15_success_vs_speed.csv",
            *(f"fig13_{s}.png" for s in grid_.SCENARIOS), *(f"fig14_{s}.gif" for s in grid_.SCENARIOS),
            *(f"replay_{s}.html" for s in grid_.SCENARIOS),
            *(f"robustness_{s}.{ext}" for s in grid_.SCENARIOS for ext in ("csv", "png"))]


def test_smoke_reproduce_makes_every_table_and_figure(smoke):
    out, wall_s = smoke
    print(f"smoke reproduce: {wall_s:.0f} s")
    for name in EXPECTED:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    text = (out / "REPORT.md").read_text()
    linked = {name.split("#")[0] for name in re.findall(r"\]\(([^)]+)\)", text)}  # a page's #focus=N
    assert set(EXPECTED) - {"REPORT.md"} <= linked
    for name in linked:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
        if name.endswith(".png"):
            assert Image.open(out / name).format == "PNG"
        if name.endswith(".gif"):
            assert Image.open(out / name).n_frames > 1
    assert f"commit: {git_commit()}" in text
    assert f"`hppo-uav reproduce --budget smoke --out {out} --workers 2`" in text
    assert "## Where we differ from the paper" in text
    assert "## Robustness: each method in wind and with noisy rays" in text
    for s in grid_.SCENARIOS:  # every method at every level, on the budget's number of test scenarios
        import csv

        with open(out / f"robustness_{s}.csv") as f:
            rows = list(csv.DictReader(f))
        levels = [("wind_mps", w) for w in robustness_section.ROBUSTNESS_WIND_MPS]
        levels += [("ray_noise_frac", robustness_section.ROBUSTNESS_RAY_NOISE_FRAC)]
        assert [(r["algorithm"], r["disturbance"], float(r["level"])) for r in rows] == [
            (a, d, v) for a in figures.REPLAY_METHODS for d, v in levels]
        assert {int(r["episodes"]) for r in rows} == {grid_.GRID_BUDGETS["smoke"].robustness_episodes}
        assert all(float(r["success_ci95_lo"]) <= float(r["success_pct"]) <= float(r["success_ci95_hi"])
                   for r in rows)
        assert all(sum(float(r[k]) for k in r if k.endswith("_pct") and k != "success_pct") == pytest.approx(
            100.0 - float(r["success_pct"])) for r in rows), "the failures add up to the rest"
        for r in rows:  # in still air without noise it is the tables' test on their first scenarios
            if r["disturbance"] == "wind_mps" and float(r["level"]) == 0.0:
                events = json.loads((out / "runs" / r["run"] / "eval.json").read_text())["per_episode"]["event"]
                first = events[:int(r["episodes"])]
                assert float(r["success_pct"]) == pytest.approx(100 * first.count("arrival") / len(first)), r["run"]
    assert "points below" in text or "points above" in text
    for n, s in ((3, "paper-5"), (4, "paper-10"), (5, "paper-15")):
        assert f"### Table {n}: {s}" in text
        rows = (out / f"table{n}_{s}.csv").read_text().splitlines()
        assert [r.split(",")[0] for r in rows[1:]] == ["hppo", "ppo", "sac", "ddpg", "planner", "reactive"]
        assert "paper_success_pct" in rows[0] and "gap_over_planner_pct" in rows[0]
    runs = grid_.unique_runs(grid_.grid("smoke", out.resolve()))
    assert all((Path(j.dir) / "eval.json").is_file() for j in runs)
    for j in runs:  # the small record of every run, apart from its policy and checkpoints
        record = out / "records" / j.name
        assert (record / "eval.json").is_file()
        if j.algo not in ("planner", "reactive"):
            assert (record / "config.json").is_file() and (record / "metrics.csv").is_file()


def test_rerun_skips_finished_runs_and_redoes_only_a_lost_one(smoke, capsys):
    out, _ = smoke
    evals = sorted(out.glob("runs/*/eval.json"))
    before = {p: p.stat().st_mtime_ns for p in evals}
    cached = {p: p.stat().st_mtime_ns for p in out.glob("robustness/*.json")}
    assert len(cached) == len(grid_.SCENARIOS) * len(figures.REPLAY_METHODS)
    capsys.readouterr()
    assert main(["reproduce", "--budget", "smoke", "--out", str(out), "--workers", "2", "--quiet"]) == 0
    assert "0 runs made now" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in evals} == before
    assert {p: p.stat().st_mtime_ns for p in out.glob("robustness/*.json")} == cached, "a re-report flies nothing"
    # A run whose result was lost (killed before it finished) is the only one made again, with the same result.
    lost = out / "runs" / "reactive-paper-5-e10"
    kept = _measured(lost)
    (lost / "eval.json").unlink()
    assert main(["reproduce", "--budget", "smoke", "--out", str(out), "--workers", "2", "--quiet"]) == 0
    assert "1 run made now" in capsys.readouterr().out
    assert _measured(lost) == kept
    assert {p: p.stat().st_mtime_ns for p in evals if p.parent != lost} == {
        p: t for p, t in before.items() if p.parent != lost}



def test_report_beside_another_grid_and_with_records_only(smoke, tmp_path, capsys):
    """A report can set another grid's success beside its own, and a run carried over as a record
    alone (no policy on disk) stays in the tables but is not flown again."""
    import shutil

    out, _ = smoke
    here, there, third = tmp_path / "here", tmp_path / "there", tmp_path / "third"
    shutil.copytree(out, here)
    shutil.copytree(out, there)
    shutil.copytree(out, third)
    carried = here / "runs" / "sac-paper-5-smoke-s0"
    for name in ("policy.json", "policy.safetensors"):
        (carried / name).unlink()
    record = json.loads((carried / "eval.json").read_text())
    record.pop("commit", None)  # a record from before records named their commit
    (carried / "eval.json").write_text(json.dumps(record))
    capsys.readouterr()
    assert main(["reproduce", "--budget", "smoke", "--out", str(here), "--report", "--quiet",
                 "--beside", str(there), "--beside", str(third)]) == 0
    text = (here / "REPORT.md").read_text()
    assert f"## This grid beside the grid in `{there}`" in text
    assert f"## This grid beside the grid in `{third}`" in text  # one table per --beside
    assert f"--beside {there} --beside {third}" in text
    assert "record only, no policy on disk" in text
    assert "not recorded" in text and git_commit() in text
    with open(here / "table3_paper-5.csv") as f:
        import csv

        sac = next(r for r in csv.DictReader(f) if r["algorithm"] == "sac")
    assert sac["seeds"] == "1" and sac["trained_at_commits"] == "not recorded"
    import csv

    with open(here / "robustness_paper-5.csv") as f:
        assert "sac" not in {r["algorithm"] for r in csv.DictReader(f)}
    with open(here / "robustness_paper-10.csv") as f:
        assert "sac" in {r["algorithm"] for r in csv.DictReader(f)}
    beside_rows = [line for line in text.splitlines() if line.startswith("| paper-5 | SAC |")]
    theirs = json.loads((there / "runs" / "sac-paper-5-smoke-s0" / "eval.json").read_text())
    assert len(beside_rows) == 2 and all(f"{100 * theirs['success_rate']:.1f}" in row for row in beside_rows)


def test_the_report_names_the_code_state_before_it_rewrites_its_own_files(smoke, tmp_path, monkeypatch):
    """A report rewritten over a committed grid must not call the checkout dirty because of the files
    it is writing itself (the replay pages carry timings, so they change on every rewrite)."""
    import shutil

    from hppo_uav.experiments import report as report_module

    out, _ = smoke
    here = tmp_path / "here"
    shutil.copytree(out, here)
    def outputs():
        return [p for pattern in ("*.png", "*.html", "*.csv") for p in here.glob(pattern)]

    for old in outputs():
        old.unlink()
    seen = []

    def state():
        seen.append(sorted(p.name for p in outputs()))
        return "the state before writing"

    monkeypatch.setattr(report_module, "_git_state", state)
    assert main(["reproduce", "--budget", "smoke", "--out", str(here), "--report", "--quiet"]) == 0
    assert seen == [[]]
    assert "- commit: the state before writing" in (here / "REPORT.md").read_text()
    assert list(here.glob("*.png")) and list(here.glob("*.html"))


def test_beside_a_missing_folder_is_one_line(tmp_path, capfd):
    assert main(["reproduce", "--budget", "smoke", "--out", str(tmp_path / "r"), "--report",
                 "--beside", str(tmp_path / "nowhere")]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--beside" in err[0] and "no such folder" in err[0]


# -- the backends give the same results --------------------------------------------------------------

def _tiny(runs: Path) -> list[dict]:
    return [grid_.make_job("hppo", "paper-5", 0, "tiny", 256, 3, runs, ["num_envs=4", "num_steps=32"]),
            grid_.make_job("sac", "paper-5", 1, "tiny", 256, 3, runs,
                        ["num_envs=4", "learning_starts=64", "log_every_steps=128", "buffer_size=1000"]),
            grid_.make_job("reactive", "paper-10", 0, "tiny", 0, 3, runs)]


def test_local_and_ray_backends_give_identical_results(tmp_path):
    pytest.importorskip("ray", reason="Ray is in the test extra: pip install -e '.[test]'")
    measured = {}
    for name in ("local", "ray"):
        jobs = _tiny(tmp_path / name / "runs")
        backend = runner.open_backend(name, 2)
        try:
            outcomes = runner.run_jobs(jobs, backend, quiet=True, workers=2)
        finally:
            backend.close()
        assert len(outcomes) == 3 and not [o["error"] for o in outcomes if o["error"]]
        measured[name] = {Path(j.dir).name: _measured(Path(j.dir)) for j in jobs}
        for j in jobs[:2]:
            measured[name][Path(j.dir).name]["policy"] = (Path(j.dir) / "policy.safetensors").read_bytes()
    assert measured["local"] == measured["ray"]
    assert {r["episodes"] for r in measured["ray"].values()} == {3}


# -- bad input: one line, exit code 2, nothing written ------------------------------------------------

@pytest.mark.parametrize("extra, fragment", [
    (["--workers", "0"], "--workers must be >= 1"),
    (["--address", "1.2.3.4:1"], "--address needs --backend ray"),
    (["--backend", "ray", "--address", "no port here"], "expected HOST:PORT"),
    (["--backend", "ray", "--address", "1.2.3.4:1"], "cannot reach the Ray cluster at 1.2.3.4:1"),
    (["--report"], "nothing to report"),
    (["--only", "hppo", "a2c"], "--only 'a2c': must be among"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capfd, extra, fragment):
    if "1.2.3.4:1" in extra and "ray" in extra:
        pytest.importorskip("ray")
    out = tmp_path / "results"
    assert main(["reproduce", "--budget", "smoke", "--out", str(out), *extra]) == 2
    captured = capfd.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hppo-uav: error:") and fragment in lines[0], captured.err
    assert captured.out == ""
    assert not out.exists()


def test_missing_ray_and_other_bad_input(tmp_path, capfd, monkeypatch):
    out = tmp_path / "results"
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    assert main(["reproduce", "--budget", "smoke", "--out", str(out), "--backend", "ray"]) == 2
    assert "Ray is not installed" in capfd.readouterr().err
    with pytest.raises(SystemExit) as exc:  # argparse's choices
        main(["reproduce", "--budget", "huge", "--out", str(out)])
    assert exc.value.code == 2
    assert "invalid choice" in capfd.readouterr().err
    afile = tmp_path / "a-file"
    afile.write_text("x")
    assert main(["reproduce", "--budget", "smoke", "--out", str(afile)]) == 2
    assert "exists and is not a folder" in capfd.readouterr().err
    assert not out.exists() and afile.read_text() == "x"


def test_dry_run_prints_the_plan_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "results"
    assert main(["reproduce", "--budget", "paper", "--out", str(out), "--workers", "2", "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert re.search(r"tables\s+54\s+0", text) and re.search(r"lr_sweep\s+12\s+0", text)
    assert re.search(r"speed_sweep\s+9\s+0", text) and "on 2 workers" in text
    assert not out.exists()
