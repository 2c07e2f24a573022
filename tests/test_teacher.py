"""The planner teacher (learners/teacher.py): its labels are the planner's plans, the clone fits them,
the one command writes each piece, resumes, and refuses bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from hppo_uav.cli import main
from hppo_uav.envs.vector import ManeuverVectorEnv
from hppo_uav.learners.policy import TrainedPolicy
from hppo_uav.learners.ppo import ActorCritic, PPOConfig
from hppo_uav.learners.teacher import TeacherConfig, clone, fly_and_label, layout_seeds, load_labels
from hppo_uav.world.physics import EV_ARRIVAL

TINY = ["--set", "num_envs=4", "--set", "num_steps=16", "--set", "low.hidden=[16,16]", "--set", "checkpoint_every=1",
        "--set", "teacher.label_steps=120", "--set", "teacher.dagger_rounds=1", "--set", "teacher.dagger_steps=60",
        "--set", "teacher.warmup_steps=64", "--set", "teacher.bc_epochs=2", "--set", "teacher.workers=1",
        "--quiet"]


def test_training_layouts_are_never_test_or_validation_layouts():
    seeds = layout_seeds(0, 0, 0, 1000) + layout_seeds(0, 1, 1, 1000)
    assert max(seeds) < 2**32  # test seeds start at 2^32, validation at 2^33
    assert len(set(seeds)) == len(seeds)


@pytest.mark.parametrize("margin", [0.0, 15.0])
def test_the_planners_flights_are_labelled_with_its_plan_and_the_labels_fly_it_home(margin):
    job = {"scenario": "paper-5", "world": {}, "steps": 10_000, "beta": 1.0, "label_every": 1, "student": None,
           "seeds": layout_seeds(3, 0, 0, 2), "margin_m": margin}
    part = fly_and_label(job)
    assert part["episodes"] == 2 and part["plans"] == 2 and part["steps"] == len(part["actions"]) == len(part["obs"])
    # Oracle: replay the labels open-loop in a fresh env from the same layouts; each flight must see the
    # recorded observations and arrive (the world is deterministic and the planner flew it).
    env = ManeuverVectorEnv(1, "paper-5", autoreset_mode="Disabled")
    row, arrived, clearance = 0, 0, np.inf
    for seed in job["seeds"]:
        obs, _ = env.reset(seed=[seed])
        while True:
            np.testing.assert_allclose(obs[0], part["obs"][row], atol=1e-6)
            obs, _, term, trunc, info = env.step(part["actions"][row][None].astype(np.float64))
            clearance = min(clearance, float(info["clearance_m"][0]))
            row += 1
            if term[0] or trunc[0]:
                arrived += int(info["event"][0] == EV_ARRIVAL)
                break
    assert row == part["steps"] and arrived == part["arrivals"] == 2
    # With a margin the plans (found around the grown threats on these layouts) keep it, as the world measures.
    assert clearance >= margin


def test_cloning_fits_a_known_mapping():
    rng = np.random.default_rng(0)
    obs = rng.normal(3.0, 2.0, size=(2048, 6)).astype(np.float32)
    w = rng.normal(size=(6, 2)) / 6
    labels = np.tanh((obs - 3.0) / 2.0 @ w).astype(np.float32)
    torch.manual_seed(0)
    model = ActorCritic(6, 2, PPOConfig(hidden=(32, 32)))
    before = float(((model.mean_and_log_std(model.normalize(torch.as_tensor(obs)))[0].detach().numpy()
                     - labels) ** 2).mean())
    loss = clone(model, obs, labels, TeacherConfig(bc_epochs=30, bc_batch=128), seed=0, set_normaliser=True)
    assert loss < 0.02 * before
    np.testing.assert_allclose(model.obs_rms.mean.numpy(), obs.mean(0), rtol=1e-5)


def test_one_command_trains_writes_each_piece_and_resumes(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--algo", "ppo", "--teacher", "planner", "--steps", "500", "--out", str(out), *TINY]) == 0
    d = out / "teacher"
    for name in ("teacher.json", "progress.json", "labels-0.npz", "labels-1.npz", "student-0.json",
                 "student-1.json", "warm.json"):
        assert (d / name).is_file(), name
    progress = json.loads((d / "progress.json").read_text())
    assert progress["stages"]["labels-0"]["steps"] == 120 and progress["stages"]["labels-1"]["steps"] == 60
    assert progress["flown_steps"] == 120 + 60 + 64
    obs, actions, episode = load_labels(d / "labels-0.npz")
    assert len(obs) == len(actions) == len(episode) == 120 and np.abs(actions).max() <= 1.0
    assert episode[0] == 0 and (np.diff(episode) >= 0).all()
    policy = TrainedPolicy.load(out)
    assert policy.algo == "ppo" and policy.meta["teacher"]["teacher_steps"] == 244
    assert policy.meta["global_step"] == 500  # 500 - 244 = 256 PPO steps, four batches of 64
    assert policy(np.zeros((1, policy.expected_observation_size()))).shape == (1, 2)
    # Resume after a kill in the middle of the teaching: the finished stages are not flown again
    # (their labels stay byte for byte), the rest is redone, PPO starts afresh.
    first = (d / "labels-0.npz").read_bytes()
    for name in ("labels-1.npz", "student-1.json", "warm.json"):
        (d / name).unlink()
    (out / "checkpoint.json").unlink()
    assert main(["train", "--resume", str(out), "--quiet"]) == 0
    assert (d / "labels-0.npz").read_bytes() == first and (d / "labels-1.npz").is_file()
    # Resume after the end: nothing is flown again.
    labels = (d / "labels-1.npz").read_bytes()
    capsys.readouterr()
    assert main(["train", "--resume", str(out), "--quiet"]) == 0
    assert (d / "labels-1.npz").read_bytes() == labels
    assert "500 env steps" in capsys.readouterr().out
    # A fresh start in the folder is refused without --force, and nothing is touched.
    assert main(["train", "--algo", "ppo", "--teacher", "planner", "--steps", "500", "--out", str(out), *TINY]) == 2
    assert "holds a run already" in capsys.readouterr().err
    assert (d / "labels-1.npz").read_bytes() == labels


@pytest.mark.parametrize("bad, fragment", [
    (["--set", "teacher.nonsense=1"], "unknown setting 'nonsense'"),
    (["--set", "teacher.beta=2"], "teacher.beta must lie in [0, 1]"),
    (["--set", "teacher.label_steps=0"], "teacher.label_steps must be >= 1"),
    (["--steps", "200"], "leaving less than one PPO batch"),
    (["--set", "env_id=Pendulum-v1"], "not on a Gymnasium task"),
    (["--set", "low.recurrent=gru"], "clones a feed-forward policy"),
    (["--set", "curriculum=paper-5:0.5,paper-10"], "does not follow a curriculum"),
])
def test_bad_teacher_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, bad, fragment):
    out = tmp_path / "x"
    args = ["train", "--algo", "ppo", "--teacher", "planner", "--steps", "500", "--out", str(out), *TINY, *bad]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_teacher_settings_without_the_teacher_are_refused(tmp_path, capsys):
    assert main(["train", "--algo", "ppo", "--out", str(tmp_path / "x"), "--set", "teacher.beta=0.5"]) == 2
    assert "need --teacher planner" in capsys.readouterr().err


def test_the_high_levels_label_is_the_action_whose_subgoal_is_the_waypoint():
    from hppo_uav.learners.subgoals import SubgoalConfig, SubgoalGeometry
    from hppo_uav.world.config import WorldConfig

    world = WorldConfig()
    geo = SubgoalGeometry(world, (1000.0, 1000.0), SubgoalConfig())
    rng = np.random.default_rng(1)
    env = ManeuverVectorEnv(64, "paper-5")
    obs, _ = env.reset(seed=5)
    action = rng.uniform(-0.95, 0.95, size=(64, 2))
    goal = geo.subgoal(obs, action)
    # Oracle: the forward map. Its goal turned back into an action and forward again is the same goal.
    np.testing.assert_allclose(geo.subgoal(obs, geo.action_for(obs, goal)), goal, atol=1e-3)


def test_hppo_is_cloned_from_the_planners_flights(tmp_path):
    out = tmp_path / "run"
    args = ["train", "--algo", "hppo", "--teacher", "planner", "--steps", "400", "--out", str(out), *TINY,
            "--set", "high.hidden=[8,8]", "--set", "num_steps=20"]
    assert main(args) == 0
    progress = json.loads((out / "teacher" / "progress.json").read_text())
    assert list(progress["stages"]) == ["labels-0", "clone-0"]  # no DAgger round, no warm-up for H-PPO
    policy = TrainedPolicy.load(out)
    assert policy.hier and policy.meta["global_step"] == 120 + 320


@pytest.mark.parametrize("levels", ["both", "high"])
def test_hppo_levels_chooses_which_levels_are_cloned(tmp_path, levels):
    from hppo_uav.learners.checkpoint import load_pair
    from hppo_uav.learners.train import Trainer

    out = tmp_path / "run"
    args = ["train", "--algo", "hppo", "--teacher", "planner", "--steps", "400", "--out", str(out), *TINY,
            "--set", "high.hidden=[8,8]", "--set", "num_steps=20", "--set", f"teacher.hppo_levels={levels}"]
    assert main(args) == 0
    student, _ = load_pair(out / "teacher" / "student-0")
    # Oracle: the untrained networks of the same run (same seed), built by the trainer itself.
    fresh = Trainer(_config(out), tmp_path / "fresh")
    for name, learner in (("low", fresh.low), ("high", fresh.high)):
        start = learner.model.state_dict()
        same = all(torch.equal(student[f"{name}.model.{k}"], v) for k, v in start.items())
        cloned = name == "high" or levels == "both"
        assert same != cloned, f"{name} level {'was not' if cloned else 'was'} cloned with hppo_levels={levels}"


def _config(out):
    from hppo_uav.learners.train import TrainConfig

    return TrainConfig.from_dict(json.loads((out / "teacher" / "teacher.json").read_text())["train"])


def test_hppo_levels_is_refused_for_flat_ppo_and_for_a_bad_value(tmp_path, capsys):
    base = ["train", "--teacher", "planner", "--steps", "500", *TINY]
    assert main([*base, "--algo", "ppo", "--out", str(tmp_path / "a"), "--set", "teacher.hppo_levels=high"]) == 2
    assert "is for --algo hppo" in capsys.readouterr().err
    assert main([*base, "--algo", "hppo", "--out", str(tmp_path / "b"), "--set", "teacher.hppo_levels=low"]) == 2
    assert "hppo_levels must be one of both, high" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
