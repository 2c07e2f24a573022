"""Bad inputs that once got through: each gives one line, exit code 2 and nothing written (or,
where the input is good after all, the right result)."""

from __future__ import annotations

import argparse
import errno
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from hppo_uav.cli import main
from hppo_uav.cli.parser import build_parser
from hppo_uav.cli.train import config_from_args
from hppo_uav.errors import UserError

TINY = ["--set", "num_envs=8", "--set", "num_steps=32", "--set", "low.hidden=[32,32]", "--set",
        "high.hidden=[16,16]", "--quiet"]
CROSSING = Path(__file__).resolve().parents[1] / "scenarios" / "crossing.yaml"


def refused(argv, capsys, fragment: str, where: Path | None = None) -> str:
    """Run the command; it must exit 2 with one line naming ``fragment`` and leave ``where`` empty."""
    before = sorted(p.name for p in where.iterdir()) if where is not None else None
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("hppo-uav: error:") and err.count("\n") == 1, err
    assert fragment in err, err
    if where is not None:
        assert sorted(p.name for p in where.iterdir()) == before, "a refused command wrote a file"
    return err


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory) -> Path:
    """A finished flat PPO run on paper-5 (paper observation: 14 numbers)."""
    out = tmp_path_factory.mktemp("bad") / "run"
    assert main(["train", "--algo", "ppo", "--steps", "256", "--out", str(out), *TINY]) == 0
    return out


def _ns(*sets: str) -> argparse.Namespace:
    return argparse.Namespace(config=None, algo="hppo", scenario="paper-5", seed=0, steps=256, set=list(sets))


# -- settings given as text ----------------------------------------------------------------------


def test_world_settings_in_e_notation_are_numbers(tmp_path, capsys):
    assert config_from_args(_ns("world.max_speed_mps=1e3")).world == {"max_speed_mps": 1000.0}
    assert config_from_args(_ns("world.reward.weights=[1,2,3,4,5e-1]")).world["reward"]["weights"]["outcome"] == 0.5
    out = tmp_path / "run"
    # 300 steps: rounded up to whole batches of 8 x 32, and the command says so.
    assert main(["train", "--algo", "ppo", "--steps", "300", "--set", "world.max_speed_mps=2e1", "--out", str(out),
                 *TINY]) == 0
    assert "300 steps rounded up to 512" in capsys.readouterr().err
    assert json.loads((out / "config.json").read_text())["world"] == {"max_speed_mps": 20.0}
    for value, fragment in (("inf", "expected a finite number"), (".nan", "expected a finite number"),
                            ("fast", "expected a number"), ("2.5", None)):
        key = "world.n_rays" if value == "2.5" else "world.max_speed_mps"
        refused(["train", "--steps", "256", "--set", f"{key}={value}", "--out", str(tmp_path / "x")], capsys,
                fragment or "expected a whole number", tmp_path)


def test_train_help_explains_seed_and_rounding():
    train = next(a for a in build_parser()._subparsers._group_actions[0].choices.items() if a[0] == "train")[1]
    helps = {a.dest: a.help or "" for a in train._actions}
    assert "seeds the networks" in helps["seed"]
    assert "round it up to whole batches" in helps["steps"]


@pytest.mark.parametrize("argv", [["demo", "--seed", "-1"], ["evaluate", "--algo", "reactive", "--seed", "-1"],
                                  ["render", "--scenario", "paper-5", "--out", "x.png", "--seed", "-1"],
                                  ["scenario", "sample", "--seed", "-1", "--out", "x.yaml"]])
def test_negative_seeds_are_refused_everywhere(argv, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "seed must be >= 0, got -1" in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


# -- the two halves of a policy pair ---------------------------------------------------------------


@pytest.mark.parametrize("edit, fragment", [
    ({"n_rays": 16}, "n_rays 16"),
    ({"observation": "rich"}, "observation 'rich'"),
    ({"low_hidden": [64, 64]}, "low.hidden [64, 64]"),
])
@pytest.mark.parametrize("half", ["policy", "checkpoint"])
def test_policy_json_that_does_not_fit_its_tensors(ppo_run, tmp_path, capsys, edit, fragment, half):
    run = tmp_path / "run"
    shutil.copytree(ppo_run, run)
    path = run / f"{half}.json"
    meta = json.loads(path.read_text())
    if "low_hidden" in edit:
        meta["config"]["low"]["hidden"] = edit["low_hidden"]
    else:
        meta["world"].update(edit)
    path.write_text(json.dumps(meta))
    err = refused(["evaluate", str(run / f"{half}.json"), "--episodes", "2"], capsys, fragment)
    assert "do not match" in err or "do not fit" in err


def test_checkpoint_whose_config_does_not_fit_its_tensors_is_refused_on_resume(ppo_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(ppo_run, run)
    for name in ("config.json", "checkpoint.json"):  # both edited alike: only the tensors disagree
        meta = json.loads((run / name).read_text())
        cfg = meta.get("config", meta)
        cfg["world"] = {"n_rays": 16}
        (run / name).write_text(json.dumps(meta))
    refused(["train", "--resume", str(run), "--quiet"], capsys, "low.model.obs_rms.mean")


# -- scenario files -------------------------------------------------------------------------------


def _map(**changes) -> dict:
    data = {"kind": "map", "start": {"x_m": 30, "y_m": 100}, "target": {"x_m": 950, "y_m": 550}}
    data.update(changes)
    return data


@pytest.mark.parametrize("data, fragment", [
    (_map(moving_threats=[{"x_m": 500, "y_m": 300, "radius_m": 20, "vx_mps": 1e300}]), "vx_mps: must be <= 1000"),
    (_map(target={"x_m": 30, "y_m": 100}), "within the arrival radius"),
    (_map(arena={"length_m": 1e300}), "arena.length_m: must be <= 100000"),
    (_map(start={"x_m": 30, "y_m": 100, "speed_mps": 1e9}), "start.speed_mps: must be <= 1000"),
    ({"kind": "generator", "threat_speed_mps": 1e300}, "threat_speed_mps: must be <= 1000"),
])
def test_scenario_values_beyond_the_physics_are_refused(data, fragment, tmp_path, capsys):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    refused(["scenario", "check", str(path)], capsys, fragment, tmp_path)


def test_huge_and_deep_scenario_files_are_refused_before_parsing(tmp_path, capsys):
    import time

    big = tmp_path / "million.yaml"
    lines = "".join(f"  - {{x_m: {j % 900 + 50}, y_m: 300, radius_m: 5}}\n" for j in range(30_000))
    big.write_text("kind: map\nstart: {x_m: 1, y_m: 1}\ntarget: {x_m: 900, y_m: 500}\nstatic_threats:\n" + lines)
    t0 = time.perf_counter()
    refused(["scenario", "check", str(big)], capsys, "bytes, more than the 262,144", tmp_path)
    assert time.perf_counter() - t0 < 5
    deep = tmp_path / "deep.yaml"
    deep.write_text("kind: map\nstart: " + "[" * 50_000)
    refused(["scenario", "check", str(deep)], capsys, "deep.yaml", tmp_path)


def test_a_run_finds_its_scenario_from_any_folder(tmp_path, capsys, monkeypatch):
    (tmp_path / "maps").mkdir()
    shutil.copy(CROSSING, tmp_path / "maps" / "wall.yaml")
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    assert main(["train", "--algo", "ppo", "--scenario", "../maps/wall.yaml", "--steps", "256", "--out", "runs/o",
                 *TINY]) == 0
    assert json.loads(Path("runs/o/config.json").read_text())["scenario"] == str(tmp_path / "maps" / "wall.yaml")
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert main(["evaluate", "work/runs/o", "--episodes", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["scenario"] == "crossing"
    (tmp_path / "maps" / "wall.yaml").unlink()  # gone: the policy's own copy of the map serves
    assert main(["evaluate", "work/runs/o", "--episodes", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["scenario"] == "crossing"


# -- --reference ----------------------------------------------------------------------------------


def _reference(path: Path, algo="planner", episodes=2, scenario="paper-5") -> str:
    per = {"event": ["arrival"] * episodes, "length_m": [1000.0] * episodes, "time_s": [100.0] * episodes}
    path.write_text(json.dumps({"algo": algo, "scenario": scenario, "test_seeds": [0, episodes - 1],
                                "per_episode": per, "planner": {"first_search": [True] * episodes}}))
    return str(path)


@pytest.mark.parametrize("kind, fragment", [
    ({"algo": "reactive"}, "not of the planner"),
    ({"episodes": 1}, "holds 1 episodes, this evaluation runs 2"),
    ({"scenario": "paper-10"}, "made on scenario 'paper-10'"),
])
def test_reference_must_be_a_planner_run_on_the_same_episodes(ppo_run, tmp_path, capsys, kind, fragment):
    ref = _reference(tmp_path / "ref.json", **kind)
    refused(["evaluate", str(ppo_run), "--episodes", "2", "--reference", ref], capsys, fragment, tmp_path)


# -- commands refused leave nothing behind ---------------------------------------------------------


@pytest.mark.parametrize("bad", [["--scenario", "paper-99"], ["--set", "world.n_rays=0"],
                                 ["--scenario", "BAD"], ["--set", "low.gamma=2"]])
def test_a_refused_train_leaves_no_folder(bad, tmp_path, capsys):
    if bad[-1] == "BAD":
        (tmp_path / "bad.yaml").write_text("kind: map\nstart: {x_m: 1}\n")
        bad = ["--scenario", str(tmp_path / "bad.yaml")]
    assert main(["train", "--steps", "256", "--out", str(tmp_path / "runs" / "o"), *bad, *TINY]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert not (tmp_path / "runs").exists()


# -- the single env and unwritable outputs --------------------------------------------------------


def test_single_env_names_the_action_shape_it_needs():
    from hppo_uav.envs.single import ManeuverEnv

    env = ManeuverEnv("paper-5")
    env.reset(seed=0)
    for bad in (np.zeros((1, 2)), np.zeros(3), [[0.0, 0.0]]):
        with pytest.raises(UserError, match=r"shape \(2,\)"):
            env.step(bad)
    env.step(np.zeros(2))


@pytest.mark.parametrize("argv", [["scenario", "sample", "--out", "OUT/m.yaml"],
                                  ["render", "--scenario", "paper-5", "--out", "OUT/f.png"]])
def test_an_unwritable_output_is_named_not_its_temporary_file(argv, tmp_path, capsys, monkeypatch):
    import os

    def no_rename(src, dst, *a, **k):
        raise PermissionError(errno.EACCES, "Permission denied", str(src), str(dst))

    monkeypatch.setattr(os, "replace", no_rename)
    argv = [a.replace("OUT", str(tmp_path)) for a in argv]
    err = refused(argv, capsys, f"{argv[-1]}: Permission denied")
    assert ".tmp" not in err
    assert [p.name for p in tmp_path.iterdir()] == [], "no temporary file is left"
