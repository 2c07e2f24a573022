"""ONNX export: every exported kind computes what the numpy controller computes, the contract is
complete, and examples/fly_onnx.py (onnxruntime and numpy only) flies like the project's controller."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")

from hppo_uav.cli import main  # noqa: E402
from hppo_uav.envs.single import ManeuverEnv  # noqa: E402
from hppo_uav.envs.vector import observation_bounds  # noqa: E402
from hppo_uav.export import export_policy  # noqa: E402
from hppo_uav.learners import SHIPPED_POLICIES  # noqa: E402
from hppo_uav.learners.policy import TrainedPolicy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
N_OBS = 10_000
PARITY = 1e-5


@pytest.fixture(scope="module")
def policies(tmp_path_factory) -> dict[str, Path]:
    """One small policy file of each kind, made here, plus the shipped H-PPO paper-5."""
    from hppo_uav.learners.baselines import SB3Config, make_env, make_model
    from hppo_uav.learners.baselines import export_policy as export_sb3
    from hppo_uav.learners.ppo import PPOConfig
    from hppo_uav.learners.train import TrainConfig, Trainer

    root = tmp_path_factory.mktemp("policies")
    out = {"paper-5": SHIPPED_POLICIES / "paper-5"}
    small = PPOConfig(hidden=(32, 32), update_epochs=1, num_minibatches=2)
    # hppo-rich: every sensing option on (sin/cos angles, border rays, velocities, closing speeds)
    for name, algo, world in (("ppo", "ppo", {}), ("hppo", "hppo", {}), ("hppo-rich", "hppo", {"variant": "rich"}),
                              ("ppo-stack", "ppo", {"frame_stack": 3, "angles": "sincos"}),
                              ("ppo-track", "ppo", {"tracked_threats": 2}),
                              ("ppo-gru", "ppo", {}), ("hppo-gru", "hppo", {})):
        gru = PPOConfig(hidden=(32, 32), update_epochs=1, num_minibatches=2, recurrent="gru", recurrent_size=16)
        cfg = TrainConfig(algo=algo, scenario="paper-5", total_steps=4 * 32, seed=1, num_envs=4, num_steps=32,
                          low=gru if name.endswith("-gru") else small,
                          high=PPOConfig(hidden=(16, 16), update_epochs=1, num_minibatches=2),
                          checkpoint_every=1, torch_threads=1, world=world)
        Trainer(cfg, root / name).run()
        out[name] = root / name
    for algo in ("sac", "ddpg", "sb3-ppo"):  # tanh squash (SAC, DDPG) and clip (SB3's PPO)
        cfg = SB3Config.from_dict({"algo": algo, "total_steps": 200, "num_envs": 4, "learning_starts": 100,
                                   "n_steps": 32, "batch_size": 64, "buffer_size": 1000})
        env, venv = make_env(cfg)
        model = make_model(cfg, env)
        model.learn(200)
        export_sb3(root / algo / "policy", cfg, model, env, venv, model.num_timesteps)
        out[algo] = root / algo
    return out


def _observations(policy: TrainedPolicy, n: int, seed: int) -> np.ndarray:
    """n observations spread over the observation box and a margin beyond it (so the normaliser's
    clip at +-10 is crossed too)."""
    env = ManeuverEnv(policy.scenario or "paper-5", config=policy.world)
    low, high = observation_bounds(env.config, env.scenario)
    span = np.maximum(high - low, 1e-3)
    rng = np.random.default_rng(seed)
    return (low - 0.25 * span + 1.5 * span * rng.random((n, low.size))).astype(np.float32)


def _session(path: Path):
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


@pytest.mark.parametrize("kind", ["ppo", "hppo", "hppo-rich", "ppo-stack", "ppo-track", "sac", "ddpg", "sb3-ppo",
                                  "paper-5", "ppo-gru", "hppo-gru"])
def test_onnx_graphs_match_the_numpy_controller_on_10000_observations(kind, policies, tmp_path):
    policy = TrainedPolicy.load(policies[kind])
    written = export_policy(policies[kind], tmp_path)
    contract = json.loads((tmp_path / "contract.json").read_text())
    assert {p.name for p in written} == {*(g["file"] for g in contract["graphs"].values()), "contract.json"}
    obs = _observations(policy, N_OBS, seed=7)
    if policy.recurrent:  # the GRU level: action and next state from (observation, state)
        rec = contract["recurrent"]
        assert rec["state_size"] == 16 and contract["graphs"][rec["graph"]]["state_input"] == "hidden"
        if policy.hier:
            goal = policy.geometry.state(obs)[0] + np.random.default_rng(8).uniform(-200, 200, (N_OBS, 2))
            obs = policy.geometry.low_obs(obs, goal, np.zeros(N_OBS, np.int64)).astype(np.float32)
        hidden = np.random.default_rng(9).normal(0, 0.5, (N_OBS, 16)).astype(np.float32)
        action, hidden_out = _session(tmp_path / contract["graphs"][rec["graph"]]["file"]).run(
            None, {"observation": obs, "hidden": hidden})
        want, want_h = policy.low.step(obs, hidden)
        assert np.abs(action - np.clip(want, -1, 1)).max() <= PARITY
        assert np.abs(hidden_out - want_h).max() <= PARITY
        return
    if not policy.hier:
        onnx_action = _session(tmp_path / "model.onnx").run(None, {"observation": obs})[0]
        expected = policy(obs.astype(np.float64))
        assert np.abs(onnx_action - expected).max() <= PARITY
        assert np.abs(onnx_action).max() <= 1.0
        return
    high = _session(tmp_path / "high.onnx").run(None, {"observation": obs})[0]
    assert np.abs(high - np.clip(policy.high(obs), -1, 1)).max() <= PARITY
    rng = np.random.default_rng(8)
    goal = policy.geometry.state(obs)[0] + rng.uniform(-200, 200, (N_OBS, 2))
    k = rng.integers(0, policy.subgoals.interval, N_OBS)
    low_obs = policy.geometry.low_obs(obs, goal, k)
    low = _session(tmp_path / "low.onnx").run(None, {"observation": low_obs})[0]
    assert np.abs(low - np.clip(policy.low(low_obs), -1, 1)).max() <= PARITY


def test_contract_describes_observation_action_and_subgoals(policies, tmp_path):
    export_policy(policies["paper-5"], tmp_path)
    c = json.loads((tmp_path / "contract.json").read_text())
    policy = TrainedPolicy.load(policies["paper-5"])
    w = policy.world
    assert c["control_period_s"] == w.dt_s
    assert c["observation"]["size"] == w.observation_size() == len(c["observation"]["entries"])
    assert [e["index"] for e in c["observation"]["entries"]] == list(range(w.observation_size()))
    np.testing.assert_allclose(c["rays"]["offsets_deg"], np.degrees(w.ray_offsets_rad))
    assert c["action"]["max_accel_mps2"] == w.max_accel_mps2
    assert c["action"]["bounds"] == [-1.0, 1.0]
    assert c["subgoals"]["interval_steps"] == policy.subgoals.interval
    assert {"units", "frames", "angles"} <= set(c)


def _measured_states(policy: TrainedPolicy, seeds: list[int], observations: list | None = None
                     ) -> tuple[list[dict], np.ndarray]:
    """Flights of the project's controller as measured states, and its actions at each (and, into
    ``observations``, the env's observation at each)."""
    env = ManeuverEnv(policy.scenario or "paper-5", config=policy.world)
    lay = env.config.observation_layout()
    big_l, vmax = env.config.detection_range_m, env.config.max_speed_mps
    states, actions = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        policy.reset()
        b = env.batch
        for step in range(120):
            s = {"episode_start": step == 0, "x_m": float(b.pos[0, 0]), "y_m": float(b.pos[0, 1]),
                 "speed_mps": float(b.speed[0]), "heading_rad": float(b.heading[0]), "step": int(b.steps[0]),
                 "target_x_m": float(b.target[0, 0]), "target_y_m": float(b.target[0, 1]),
                 "ray_ranges_m": (obs[lay["rays"]].astype(np.float64) * big_l).tolist()}
            if "ray_velocities" in lay:
                s["ray_threat_velocity_mps"] = (obs[lay["ray_velocities"]].astype(np.float64)
                                                * vmax).reshape(-1, 2).tolist()
            if "ray_closing_speed" in lay:
                s["ray_closing_speed_mps"] = (obs[lay["ray_closing_speed"]].astype(np.float64) * vmax).tolist()
            if "tracked_threats" in lay:  # the tracker's picture: every threat, the example picks
                s["tracked_threats"] = [{"x_m": float(b.threat_pos[0, k, 0]), "y_m": float(b.threat_pos[0, k, 1]),
                                         "radius_m": float(b.threat_radius[0, k]),
                                         "vx_mps": float(b.threat_vel[0, k, 0]), "vy_mps": float(b.threat_vel[0, k, 1])}
                                        for k in range(b.threat_radius.shape[1])]
            action = policy(obs[None, :])[0]
            if observations is not None:
                observations.append(obs.copy())
            states.append(s)
            actions.append(action)
            obs, _, term, trunc, _ = env.step(action)
            if term or trunc:
                break
    return states, np.array(actions)


@pytest.mark.parametrize("kind", ["paper-5", "ppo", "hppo-rich", "ppo-stack", "ppo-track", "ppo-gru", "hppo-gru"])
def test_fly_onnx_example_acts_as_the_projects_controller(kind, policies, tmp_path):
    export_policy(policies[kind], tmp_path / "export")
    states, expected = _measured_states(TrainedPolicy.load(policies[kind]), seeds=[3, 4])
    (tmp_path / "states.json").write_text(json.dumps(states))
    # Run the example as a script and check it never imported torch or this package.
    code = ("import runpy, sys; sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__'); "
            "bad = [m for m in ('torch', 'hppo_uav') if m in sys.modules]; sys.exit(f'imported {bad}' if bad else 0)")
    subprocess.run([sys.executable, "-c", code, str(ROOT / "examples" / "fly_onnx.py"), str(tmp_path / "export"),
                    str(tmp_path / "states.json"), "--out", str(tmp_path / "actions.json")], check=True, cwd=tmp_path)
    got = json.loads((tmp_path / "actions.json").read_text())
    assert len(got) == len(states)
    assert np.abs(np.array([g["action"] for g in got]) - expected).max() <= PARITY
    assert all(abs(g["accel_mps2"] - g["action"][0] * 10.0) < 1e-9 for g in got)


def test_export_bad_input_is_one_line_exit_2(tmp_path, capsys, monkeypatch):
    assert main(["export", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")]) == 2
    assert "no such run folder" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    import builtins

    real_import = builtins.__import__

    def no_onnx(name, *args, **kwargs):
        if name == "onnx" or name.startswith("onnx."):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_onnx)
    assert main(["export", "paper-5", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "hppo-uav[export]" in err
    assert not (tmp_path / "o").exists()


def test_contract_names_every_entry_of_a_rich_observation(policies, tmp_path):
    export_policy(policies["hppo-rich"], tmp_path)
    c = json.loads((tmp_path / "contract.json").read_text())
    w = TrainedPolicy.load(policies["hppo-rich"]).world
    names = [e["name"] for e in c["observation"]["entries"]]
    lay = w.observation_layout()
    assert len(names) == w.observation_size() == len(set(names))
    assert names[lay["heading"]] == ["heading_cos", "heading_sin"]
    assert names[lay["bearing"]] == ["target_bearing_cos", "target_bearing_sin"]
    assert names[lay["border_rays"]] == [f"ray_{r}_border" for r in range(w.n_rays)]
    assert names[lay["ray_closing_speed"]] == [f"ray_{r}_closing_speed" for r in range(w.n_rays)]
    assert names[lay["target_distance"]] == ["target_distance"] and names[lay["time"]] == ["time"]


def test_contract_names_the_tracked_threats(policies, tmp_path):
    export_policy(policies["ppo-track"], tmp_path)
    c = json.loads((tmp_path / "contract.json").read_text())
    w = TrainedPolicy.load(policies["ppo-track"]).world
    names = [e["name"] for e in c["observation"]["entries"]]
    features = ("edge", "bearing_cos", "bearing_sin", "radius", "velocity_forward", "velocity_left", "present")
    assert len(names) == w.observation_size() == c["observation"]["size"] == 14 + 14
    assert names[w.observation_layout()["tracked_threats"]] == [f"threat_{t}_{f}" for t in range(2) for f in features]


def test_fly_onnx_builds_the_envs_observation_with_tracked_threats(policies, tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("fly_onnx", ROOT / "examples" / "fly_onnx.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    export_policy(policies["ppo-track"], tmp_path)
    observations: list[np.ndarray] = []
    states, _ = _measured_states(TrainedPolicy.load(policies["ppo-track"]), seeds=[3, 4], observations=observations)
    controller = example.OnnxController(tmp_path)
    lay = TrainedPolicy.load(policies["ppo-track"]).world.observation_layout()["tracked_threats"]
    seen = 0
    for s, obs in zip(states, observations, strict=True):
        if s["episode_start"]:
            controller.reset()
        built = controller.observation(s)[0]
        np.testing.assert_allclose(built, obs, atol=2e-6)
        seen += int(obs[lay][6] == 1.0)
    assert seen > 10  # the flights meet threats within range


def test_contract_of_a_stacked_observation_repeats_the_frame(policies, tmp_path):
    export_policy(policies["ppo-stack"], tmp_path)
    c = json.loads((tmp_path / "contract.json").read_text())
    names = [e["name"] for e in c["observation"]["entries"]]
    d = TrainedPolicy.load(policies["ppo-stack"]).world.frame_size()
    assert len(names) == 3 * d == c["observation"]["size"]
    assert names[d:2 * d] == [f"{n}@-1" for n in names[:d]] and names[2 * d:] == [f"{n}@-2" for n in names[:d]]
