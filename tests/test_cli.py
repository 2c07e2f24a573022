"""The command line: the main job, pictures, scenario commands, and one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from PIL import Image

from hppo_uav.cli import main


def test_demo_writes_table_png_and_gif(tmp_path, capsys):
    """The main job flies the shipped general policy on paper-5."""
    assert main(["demo", "--episodes", "4", "--out", str(tmp_path), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["controller"] == "shipped" and result["scenario"] == "paper-5"
    shipped = json.loads((Path(__file__).resolve().parents[1] / "src/hppo_uav/policies/general.json").read_text())
    assert result["policy_commit"] == shipped["commit"] and f"commit {shipped['commit']}" in result["policy"]
    assert result["episodes"] == 4
    assert sum(result["events"].values()) == 4
    assert 0.0 <= result["success_rate"] <= 1.0
    assert Image.open(tmp_path / "demo.png").format == "PNG"
    assert Image.open(tmp_path / "demo.gif").n_frames > 1


def test_demo_behind_the_shield_names_it_and_counts_its_vetoes(tmp_path, capsys):
    assert main(["demo", "--episodes", "3", "--out", str(tmp_path), "--json", "--shield"]) == 0
    result = json.loads(capsys.readouterr().out)
    shield = result["shield"]
    assert shield["check"] in ("hold", "recover") and shield["horizon_steps"] >= 1
    flown = sum(result["per_episode"]["time_s"])  # one decision a second: the evaluation's flights only
    assert shield["decisions"] == flown and 0 <= shield["interventions"] <= flown
    assert main(["demo", "--episodes", "2", "--out", str(tmp_path), "--shield-steps", "3"]) == 2
    assert "need --shield" in capsys.readouterr().err


@pytest.mark.parametrize("preset", ["paper-5", "paper-10", "paper-15"])
def test_shipped_policies_load_and_fly(preset):
    from hppo_uav.cli.demo import shipped_policy
    from hppo_uav.evaluation import policy_env
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.rollout import fly

    policy = TrainedPolicy.load(shipped_policy(preset))
    assert policy.algo == "hppo" and policy.scenario == preset
    flight = fly(policy_env(policy, None), policy, seed=2**32)
    assert flight.event in ("arrival", "collision", "out_of_bounds", "timeout")


def test_the_general_policy_is_sac_with_16_rays_trained_on_the_mixture():
    from hppo_uav.cli.demo import demo_policy
    from hppo_uav.evaluation import policy_env
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.rollout import fly

    policy = TrainedPolicy.load(demo_policy(None, "paper-15"))
    assert policy.algo == "sac" and policy.scenario == "mixed" and policy.world.n_rays == 16
    env = policy_env(policy, "paper-15")
    assert env.scenario.name == "paper-15" and env.observation_space.shape == (8 + 16,)
    flight = fly(env, policy, seed=2**32)
    assert flight.event in ("arrival", "collision", "out_of_bounds", "timeout")


def test_evaluate_takes_a_shipped_policy_by_name(tmp_path, capsys, monkeypatch):
    """`evaluate paper-5` flies the shipped paper-5 policy (as replay and export accept the name),
    and gives the same episodes as naming its file."""
    from hppo_uav.cli.demo import shipped_policy

    monkeypatch.chdir(tmp_path)  # no folder called paper-5 here
    assert main(["evaluate", "paper-5", "--episodes", "3", "--json"]) == 0
    by_name = json.loads(capsys.readouterr().out)
    assert main(["evaluate", str(shipped_policy("paper-5").with_suffix(".json")), "--episodes", "3", "--json"]) == 0
    by_file = json.loads(capsys.readouterr().out)
    assert by_name["scenario"] == "paper-5" and by_name["algo"] == "hppo"
    assert by_name["per_episode"]["event"] == by_file["per_episode"]["event"]
    # the record names the code that flew it and the code that trained the policy
    from hppo_uav.learners.train import git_commit

    shipped_meta = json.loads(shipped_policy("paper-5").with_suffix(".json").read_text())
    assert by_name["commit"] == git_commit()
    assert by_name["trained_commit"] == shipped_meta["commit"] != ""


def test_a_shipped_name_is_its_file_unless_a_path_of_that_name_exists(tmp_path, monkeypatch):
    from hppo_uav.learners import SHIPPED_POLICIES, policy_path

    monkeypatch.chdir(tmp_path)
    assert policy_path("paper-5") == str(SHIPPED_POLICIES / "paper-5")
    assert policy_path("no-such-policy") == "no-such-policy"  # left for the loader's own error
    (tmp_path / "paper-5").mkdir()
    assert policy_path("paper-5") == "paper-5"


def test_the_sweep_flies_a_shipped_policy_by_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["evaluate", "paper-5", "--episodes", "2", "--sweep", "wind_mps=0,3", "--sweep-png", "w.png", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["algo"] == "hppo" and [r["level"] for r in out["levels"]] == [0.0, 3.0]
    assert (tmp_path / "w.png").read_bytes()[:4] == b"\x89PNG"


def test_demo_flies_the_general_policy_on_any_map_and_hppo_on_its_preset(tmp_path, capsys):
    """The general policy flies a fixed map of no preset; --policy hppo flies the preset's H-PPO
    policy, which a map without a preset does not have (a clear error, exit 2)."""
    crossing = Path(__file__).resolve().parents[1] / "scenarios" / "crossing.yaml"
    assert main(["demo", "--scenario", str(crossing), "--episodes", "1", "--out", str(tmp_path), "--json"]) == 0
    general = json.loads(capsys.readouterr().out)
    assert general["scenario"] == "crossing" and general["policy"].startswith("SAC")
    assert main(["demo", "--policy", "hppo", "--episodes", "2", "--out", str(tmp_path), "--json"]) == 0
    hppo = json.loads(capsys.readouterr().out)
    assert hppo["policy"].startswith("H-PPO") and hppo["scenario"] == "paper-5"
    assert main(["demo", "--policy", "paper-5", "--episodes", "2", "--out", str(tmp_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["per_episode"] == hppo["per_episode"]
    assert main(["demo", "--policy", "hppo", "--scenario", str(crossing), "--out", str(tmp_path)]) == 2
    assert "no shipped H-PPO policy for" in capsys.readouterr().err
    assert main(["demo", "--policy", "general", "--controller", "greedy", "--out", str(tmp_path)]) == 2
    assert "only the shipped controller flies a policy" in capsys.readouterr().err
    assert main(["demo", "--policy", "nowhere-7", "--out", str(tmp_path / "new")]) == 2
    assert "nowhere-7: no such run folder" in capsys.readouterr().err and not (tmp_path / "new").exists()


def test_render_png_and_gif_next_to_it(tmp_path, capsys):
    out = tmp_path / "sub" / "flight.png"
    assert main(["render", "--scenario", "paper-10", "--seed", "2", "--out", str(out), "--gif"]) == 0
    assert out.is_file() and out.with_suffix(".gif").is_file()
    assert "paper-10 seed 2" in capsys.readouterr().out


def test_scenario_sample_check_and_refuse_overwrite(tmp_path, capsys):
    target = tmp_path / "m.yaml"
    assert main(["scenario", "sample", "--scenario", "paper-15", "--seed", "3", "--out", str(target)]) == 0
    data = yaml.safe_load(target.read_text())
    assert data["kind"] == "map" and len(data["static_threats"]) == 8 and len(data["moving_threats"]) == 7
    before = target.read_text()
    assert main(["scenario", "sample", "--seed", "4", "--out", str(target)]) == 2
    assert "exists" in capsys.readouterr().err
    assert target.read_text() == before, "a refused command must not touch the file"
    assert main(["scenario", "check", str(target)]) == 0
    assert "a path exists" in capsys.readouterr().out


def test_scenario_check_reports_blocked_map(tmp_path, capsys):
    wall = [{"x_m": 500, "y_m": y, "radius_m": 60} for y in range(0, 601, 100)]
    path = tmp_path / "wall.yaml"
    path.write_text(yaml.safe_dump({"kind": "map", "start": {"x_m": 30, "y_m": 100},
                                    "target": {"x_m": 950, "y_m": 550}, "static_threats": wall}))
    assert main(["scenario", "check", str(path)]) == 1
    assert "NO path" in capsys.readouterr().out


def test_scenario_stats_json(capsys):
    assert main(["scenario", "stats", "--scenario", "paper-5", "--draws", "50", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["scenario"] == "paper-5" and row["scenarios"] == 50
    assert 0.0 <= row["rejected_share"] < 1.0


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["render", "--scenario", "no-such-preset", "--out", "x.png"], "unknown scenario 'no-such-preset'"),
        (["render", "--scenario", "paper-5", "--out", "x.jpg"], "must end in .png"),
        (["demo", "--episodes", "0"], "--episodes must be >= 1"),
        (["demo", "--episodes", "many"], "invalid int value"),
        (["scenario", "check", "missing.yaml"], "no such file"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_input_is_one_line_exit_2(argv, fragment, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc_info:
        raise SystemExit(main(argv))
    assert exc_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hppo-uav: error:") and fragment in err
    assert len(err.splitlines()) == 1
    assert list(tmp_path.iterdir()) == [], "nothing may be written on bad input"


def test_malformed_file_from_a_real_process(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("kind: map\nstart: {x_m: 30, y_m: 150}\ntarget: {x_m: 950, y_m: 550}\n"
                   "static_threats:\n  - {x_m: 400, y_m: 180, radius_m: abc}\n")
    proc = subprocess.run([sys.executable, "-m", "hppo_uav.cli", "render", "--scenario", str(bad),
                           "--out", str(tmp_path / "f.png")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"hppo-uav: error: scenario file {bad}: static_threats[0].radius_m: must be a finite number, got 'abc'"]
    assert "Traceback" not in proc.stderr
    assert not Path(tmp_path / "f.png").exists()
