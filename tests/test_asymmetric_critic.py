"""The asymmetric critic: the true threat list it sees in training, and that the actor never does."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode
from shapely.geometry import Point

from hppo_uav import Threat
from hppo_uav.envs.vector import CRITIC_THREAT_FEATURES, ManeuverVectorEnv
from hppo_uav.errors import UserError
from hppo_uav.learners.checkpoint import load_pair
from hppo_uav.learners.policy import TrainedPolicy
from hppo_uav.learners.ppo import PPO, PPOConfig
from hppo_uav.learners.train import Interrupted, TrainConfig, Trainer
from hppo_uav.world.scenario import FixedMap


def test_the_true_threat_list_in_the_uav_frame_nearest_first():
    """A UAV at (100, 300) heading north; a static threat 200 m ahead and a moving one 200 m to its
    right. Edge distances against shapely's (a buffered point: a polygon within 0.1 m of the circle)."""
    m = FixedMap(start_xy_m=(100.0, 300.0), target_xy_m=(900.0, 300.0), heading_deg=90.0, speed_mps=10.0,
                 static_threats=(Threat(100.0, 500.0, 50.0),), moving_threats=(Threat(300.0, 300.0, 30.0, 0.0, 5.0),),
                 name="critic-map")
    env = ManeuverVectorEnv(1, m, critic_threats=3)
    env.reset(seed=0)
    f = env.true_threats().reshape(3, CRITIC_THREAT_FEATURES)
    d, vmax = env.config.detection_range_m, env.config.max_speed_mps
    uav = Point(100.0, 300.0)
    edge_a = uav.distance(Point(100.0, 500.0).buffer(50.0, 256))
    edge_b = uav.distance(Point(300.0, 300.0).buffer(30.0, 256))
    assert edge_a < edge_b
    np.testing.assert_allclose(f[0], [200 / d, 0.0, 50 / d, 0.0, 0.0, edge_a / d, 1.0], atol=1e-3)
    np.testing.assert_allclose(f[1], [0.0, -200 / d, 30 / d, 5 / vmax, 0.0, edge_b / d, 1.0], atol=1e-3)
    np.testing.assert_array_equal(f[2], 0.0)  # no third threat: an empty row


def test_the_final_threat_list_of_an_ended_episode_is_its_last_state():
    """In SAME_STEP mode the env resets an ended sub-env at once; ``final_true_threats`` is the list
    of the state it ended in, as a NEXT_STEP env (which resets on the next step) shows it."""
    same = ManeuverVectorEnv(8, "paper-10", autoreset_mode=AutoresetMode.SAME_STEP, critic_threats=5)
    nxt = ManeuverVectorEnv(8, "paper-10", critic_threats=5)
    same.reset(seed=4)
    nxt.reset(seed=4)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(80):
        a = rng.uniform(-1, 1, (8, 2))
        if nxt._needs_reset.any():  # keep the two in step: the NEXT_STEP env spends a step resetting
            break
        _, _, term, trunc, info = same.step(a)
        nxt.step(a)
        done = term | trunc
        if done.any():
            np.testing.assert_array_equal(info["final_true_threats"][done], nxt.true_threats()[done])
            assert not info["final_true_threats"][~done].any()
            ended += int(done.sum())
            break
        np.testing.assert_array_equal(same.true_threats(), nxt.true_threats())
    assert ended > 0


def test_the_actor_never_sees_the_extra_inputs():
    torch.manual_seed(0)
    ppo = PPO(5, 2, PPOConfig(hidden=(16, 16), critic_threats=1), 4, 8, critic_extra=7)
    obs = np.random.default_rng(1).normal(size=(4, 5)).astype(np.float32)
    extra = np.random.default_rng(2).normal(size=(4, 7)).astype(np.float32)
    torch.manual_seed(5)
    xn, a1, lp1, v1 = ppo.act(obs, extra=extra)
    torch.manual_seed(5)
    _, a2, lp2, v2 = ppo.act(obs, update_stats=False, extra=extra + 3.0)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(lp1, lp2)
    assert not np.allclose(v1, v2) and xn.shape == (4, 12)
    with pytest.raises(RuntimeError, match="asymmetric"):
        ppo.value(obs)


def tiny(**kw) -> TrainConfig:
    args = dict(algo="ppo", scenario="paper-5", total_steps=4 * 8 * 24, seed=3, num_envs=8, num_steps=24,
                low=PPOConfig(hidden=(16, 16), update_epochs=2, num_minibatches=2, critic_threats=4),
                checkpoint_every=1, torch_threads=1)
    args.update(kw)
    return TrainConfig(**args)


def _table(path):
    with open(path / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k != "charts/SPS"} for r in csv.DictReader(f)]


def test_a_run_with_the_asymmetric_critic_resumes_exactly_and_ships_a_plain_policy(tmp_path):
    cfg = tiny()
    Trainer(cfg, tmp_path / "a").run()
    killed = Trainer(cfg, tmp_path / "c")
    with pytest.raises(Interrupted):  # as SIGTERM after the second iteration
        killed.run(lambda step, row: setattr(killed, "stop_requested", row["iteration"] == 2))
    resumed = Trainer(cfg, tmp_path / "c", resume=True)
    resumed.run()
    assert _table(tmp_path / "c") == _table(tmp_path / "a")
    assert math.isfinite(float(_table(tmp_path / "a")[-1]["losses/value_loss"]))
    ckpt, _ = load_pair(tmp_path / "a" / "checkpoint")
    assert ckpt["low.model.critic.0.weight"].shape == (16, 14 + 4 * CRITIC_THREAT_FEATURES)
    assert ckpt["low.model.critic_rms.mean"].abs().sum() > 0  # its normaliser learned the lists
    # The policy file is a plain flat-PPO policy: the same tensors as a symmetric run's.
    Trainer(tiny(low=PPOConfig(hidden=(16, 16), update_epochs=2, num_minibatches=2)), tmp_path / "s").run()
    pa, _ = load_pair(tmp_path / "a" / "policy")
    ps, _ = load_pair(tmp_path / "s" / "policy")
    assert pa.keys() == ps.keys() and all(pa[k].shape == ps[k].shape for k in pa)
    policy = TrainedPolicy.load(tmp_path / "a")
    env = ManeuverVectorEnv(1, "paper-5", config=policy.world)
    obs, _ = env.reset(seed=0)
    assert policy(obs).shape == (1, 2)


@pytest.mark.parametrize("kw, fragment", [
    ({"low": PPOConfig(critic_threats=-1)}, "critic_threats must be an integer >= 0"),
    ({"low": PPOConfig(critic_threats=3, recurrent="gru")}, "feed-forward"),
    ({"algo": "hppo", "low": PPOConfig(critic_threats=3)}, "flat PPO"),
    ({"high": PPOConfig(critic_threats=3)}, "high.critic_threats"),
])
def test_bad_asymmetric_settings_are_refused_in_one_line(kw, fragment):
    with pytest.raises(UserError, match=fragment):
        TrainConfig(**{"algo": "ppo", **kw}).check()
