"""Disturbances of the world: each against a closed form or an undisturbed twin on the same seeds;
off by default; seeded; settable from YAML, --set and the evaluate sweep."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hppo_uav.cli import main
from hppo_uav.envs.vector import ManeuverVectorEnv
from hppo_uav.errors import UserError
from hppo_uav.world.config import DisturbanceConfig, WorldConfig
from hppo_uav.world.scenario import PRESETS, FixedMap, Threat, load_scenario

EMPTY = FixedMap((100.0, 300.0), (950.0, 300.0), heading_deg=0.0, speed_mps=10.0, name="empty")
CROWDED = "paper-15"


def _twins(scenario, n: int, seed: int, **disturbances):
    still = ManeuverVectorEnv(n, scenario, seed=seed)
    noisy = ManeuverVectorEnv(n, scenario, seed=seed, disturbances=disturbances)
    return still, noisy, still.reset(seed=seed)[0], noisy.reset(seed=seed)[0]


def test_off_by_default_and_in_the_presets():
    assert not WorldConfig().disturbances.active
    assert all(p.disturbances is None for p in PRESETS.values())
    env = ManeuverVectorEnv(4, "paper-5", disturbances={"wind_mps": 0.0, "ray_noise_frac": 0.0})
    assert not env.disturbed


def test_wind_carries_the_uav_over_ground():
    env = ManeuverVectorEnv(1, EMPTY, disturbances={"wind_mps": 3.0, "wind_direction_deg": 90.0})
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros((1, 2)))
    # 10 s at 10 m/s along x, plus 3 m/s of wind along y
    np.testing.assert_allclose(env.pos[0], [100.0 + 100.0, 300.0 + 30.0], atol=1e-9)
    np.testing.assert_allclose(env.wind_mps[0], [0.0, 3.0], atol=1e-12)


def test_wind_direction_is_drawn_per_episode_when_unset():
    env = ManeuverVectorEnv(500, EMPTY, seed=1, disturbances={"wind_mps": 2.0})
    env.reset(seed=1)
    np.testing.assert_allclose(np.hypot(*env.wind_mps.T), 2.0)
    angle = np.arctan2(env.wind_mps[:, 1], env.wind_mps[:, 0])
    assert np.histogram(angle, bins=4, range=(-math.pi, math.pi))[0].min() > 80  # uniform: 125 expected per bin


def test_gusts_are_an_ornstein_uhlenbeck_process():
    sigma, tau = 1.5, 5.0
    env = ManeuverVectorEnv(4000, EMPTY, seed=2, disturbances={"gust_std_mps": sigma, "gust_time_constant_s": tau})
    env.reset(seed=2)
    before = env.gust_mps.copy()
    env.step(np.zeros((4000, 2)))
    after = env.gust_mps.copy()
    assert np.std(before) == pytest.approx(sigma, rel=0.05)
    assert np.std(after) == pytest.approx(sigma, rel=0.05)  # stationary
    corr = np.corrcoef(before.ravel(), after.ravel())[0, 1]
    assert corr == pytest.approx(math.exp(-1.0 / tau), abs=0.03)


def test_ray_noise_is_proportional_to_the_true_range_and_leaves_the_flight_alone():
    still, noisy, o1, o2 = _twins(CROWDED, 256, 3, ray_noise_frac=0.1)
    rays = still.config.observation_layout()["rays"]
    rel = []
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.uniform(-1, 1, (256, 2))
        o1, r1, *_ = still.step(a)
        o2, r2, *_ = noisy.step(a)
        np.testing.assert_array_equal(still.pos, noisy.pos)  # sensing only
        np.testing.assert_array_equal(r1, r2)  # the reward's R_safe reads the true ranges
        hit = (o1[:, rays] < 1.0) & (o1[:, rays] > 0.05) & (o2[:, rays] < 1.0)
        rel.append((o2[:, rays][hit] - o1[:, rays][hit]) / o1[:, rays][hit])
    rel = np.concatenate(rel)
    assert rel.size > 2000
    assert np.mean(rel) == pytest.approx(0.0, abs=0.01)
    assert np.std(rel) == pytest.approx(0.1, rel=0.1)


def test_ray_dropout_reads_nothing_seen_and_quantisation_rounds():
    still, _, o1, o2 = _twins(CROWDED, 256, 4, ray_dropout_prob=0.3)
    rays = still.config.observation_layout()["rays"]
    hit = o1[:, rays] < 1.0
    lost = o2[:, rays][hit] == 1.0
    assert lost.mean() == pytest.approx(0.3, abs=0.05)
    np.testing.assert_array_equal(o2[:, rays][hit][~lost], o1[:, rays][hit][~lost])
    _, quant, _, oq = _twins(CROWDED, 64, 4, ray_quantum_m=5.0)
    metres = oq[:, rays].astype(np.float64) * quant.config.detection_range_m
    np.testing.assert_allclose(metres, 5.0 * np.round(metres / 5.0), atol=1e-3)
    np.testing.assert_allclose(metres, o1[:64, rays] * quant.config.detection_range_m, atol=2.5 + 1e-3)


def test_position_and_heading_noise_in_the_observation_only():
    still, noisy, o1, o2 = _twins(CROWDED, 2000, 5, position_noise_m=4.0, heading_noise_deg=3.0)
    ax = still.scenario.arena.length_m
    dx = (o2[:, 0].astype(np.float64) - o1[:, 0]) * ax
    db = np.angle(np.exp(1j * math.pi * (o2[:, 3].astype(np.float64) - o1[:, 3])))
    assert np.std(dx) == pytest.approx(4.0, rel=0.08)
    assert np.degrees(np.std(db)) == pytest.approx(3.0, rel=0.08)
    np.testing.assert_array_equal(still.pos, noisy.pos)


def test_actuation_delay_applies_the_command_k_steps_late():
    k = 3
    centre = FixedMap((500.0, 300.0), (950.0, 300.0), static_threats=(Threat(700.0, 120.0, 60.0),), name="centre")
    still, late, _, _ = _twins(centre, 8, 6, action_delay_steps=k)  # no episode ends within 12 steps
    rng = np.random.default_rng(1)
    commands = rng.uniform(-1, 1, (12, 8, 2))
    for t in range(12):
        still.step(commands[t - k] if t >= k else np.zeros((8, 2)))
        late.step(commands[t])
        np.testing.assert_array_equal(still.pos, late.pos)
        np.testing.assert_array_equal(still.heading, late.heading)


def test_threat_speed_and_heading_randomised_within_bounds_same_layouts():
    still, jit, _, _ = _twins(CROWDED, 300, 7, threat_speed_jitter_frac=0.25, threat_heading_jitter_deg=30.0)
    np.testing.assert_array_equal(still.threat_pos, jit.threat_pos)  # the same scenarios
    moving = np.hypot(*still.threat_vel.transpose(2, 0, 1)) > 0
    v0, v1 = still.threat_vel[moving], jit.threat_vel[moving]
    ratio = np.hypot(*v1.T) / np.hypot(*v0.T)
    turn = np.degrees(np.angle((v1[:, 0] + 1j * v1[:, 1]) / (v0[:, 0] + 1j * v0[:, 1])))
    assert ratio.min() >= 0.75 - 1e-9 and ratio.max() <= 1.25 + 1e-9 and ratio.std() > 0.1
    assert np.abs(turn).max() <= 30.0 + 1e-6 and turn.std() > 10


ALL_ON = {"wind_mps": 3.0, "gust_std_mps": 1.0, "ray_noise_frac": 0.1, "ray_dropout_prob": 0.1, "ray_quantum_m": 1.0,
          "position_noise_m": 2.0, "heading_noise_deg": 2.0, "action_delay_steps": 2,
          "threat_speed_jitter_frac": 0.2, "threat_heading_jitter_deg": 20.0}


@pytest.mark.parametrize("n", [4, 96])  # the one-core and the multi-core kernels
def test_seeded_deterministic_and_resumable(n):
    def run(env, steps, start=0):
        rng = np.random.default_rng(start)
        return [env.step(rng.uniform(-1, 1, (n, 2)))[0] for _ in range(steps)]

    a = ManeuverVectorEnv(n, CROWDED, disturbances=ALL_ON)
    b = ManeuverVectorEnv(n, CROWDED, disturbances=ALL_ON)
    a.reset(seed=11)
    b.reset(seed=11)
    for x, y in zip(run(a, 30), run(b, 30), strict=True):
        np.testing.assert_array_equal(x, y)
    state = a.get_state()
    c = ManeuverVectorEnv(n, CROWDED, disturbances=ALL_ON)
    c.set_state(*state)
    for x, y in zip(run(a, 30, 1), run(c, 30, 1), strict=True):
        np.testing.assert_array_equal(x, y)


def test_settings_from_yaml_and_set_and_bad_values(tmp_path, capsys):
    path = tmp_path / "windy.yaml"
    path.write_text("kind: generator\nstatic_threats: 2\nmoving_threats: 1\n"
                    "disturbances:\n  wind_mps: 4\n  ray_dropout_prob: 0.2\n")
    scenario = load_scenario(str(path))
    assert scenario.disturbances == DisturbanceConfig(wind_mps=4.0, ray_dropout_prob=0.2)
    env = ManeuverVectorEnv(2, str(path))
    assert env.disturbed and env.config.disturbances.wind_mps == 4.0
    assert WorldConfig.from_dict({"disturbances": {"action_delay_steps": 2}}).disturbances.action_delay_steps == 2
    with pytest.raises(UserError, match=r"disturbances\.ray_dropout_prob must lie in"):
        WorldConfig.from_dict({"disturbances": {"ray_dropout_prob": 2}})
    with pytest.raises(UserError, match="unknown field windy"):
        WorldConfig.from_dict({"disturbances": {"windy": 2}})
    path.write_text("kind: generator\ndisturbances:\n  wind_mps: -1\n")
    assert main(["scenario", "check", str(path)]) == 2
    assert "wind_mps must be >= 0" in capsys.readouterr().err
    assert main(["train", "--algo", "ppo", "--steps", "10", "--out", str(tmp_path / "r"),
                 "--set", "world.disturbances.heading_noise_deg=-3"]) == 2
    assert "heading_noise_deg" in capsys.readouterr().err


def test_sweep_prints_a_table_and_writes_a_png(tmp_path, capsys):
    png = tmp_path / "wind.png"
    argv = ["evaluate", "--algo", "reactive", "--scenario", "paper-5", "--episodes", "4", "--sweep", "wind_mps=0,5",
            "--sweep-png", str(png), "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["level"] for r in out["levels"]] == [0.0, 5.0]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["evaluate", "--algo", "reactive", "--scenario", "paper-5", "--episodes", "4", "--json"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert out["levels"][0]["success_rate"] == plain["success_rate"]  # level 0: the still world, same seeds
    assert out["levels"][0]["events"] == plain["events"]
    assert main(["evaluate", "--algo", "reactive", "--sweep", "gale=1,2"]) == 2
    assert "gale" in capsys.readouterr().err
    assert main(["evaluate", "--algo", "reactive", "--sweep", "ray_dropout_prob=0,3", "--sweep-png",
                 str(tmp_path / "x.png")]) == 2
    assert "ray_dropout_prob must lie in" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()
