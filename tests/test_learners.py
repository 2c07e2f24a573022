"""The PPO core, H-PPO's sub-goals, checkpoints, resume and determinism."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from hppo_uav.errors import UserError
from hppo_uav.learners.checkpoint import load_pair, save_pair
from hppo_uav.learners.policy import NumpyActor, TrainedPolicy
from hppo_uav.learners.ppo import PPO, Buffer, NonFiniteError, PPOConfig, RunningMeanStd
from hppo_uav.learners.subgoals import SubgoalConfig, SubgoalGeometry
from hppo_uav.learners.train import Interrupted, TrainConfig, Trainer
from hppo_uav.world.config import WorldConfig


def reference_gae(rewards, values, dones, last_value, gamma, lam):
    """Textbook GAE for one trajectory stream (Schulman et al. 2016, eq. 16), a plain loop."""
    n = len(rewards)
    adv = [0.0] * n
    gae = 0.0
    for t in reversed(range(n)):
        next_v = last_value if t == n - 1 else values[t + 1]
        nonterminal = 0.0 if dones[t] else 1.0
        delta = rewards[t] + gamma * next_v * nonterminal - values[t]
        gae = delta + gamma * lam * nonterminal * gae
        adv[t] = gae
    return adv


def test_gae_matches_textbook_loop():
    rng = np.random.default_rng(0)
    t, n, gamma, lam = 50, 3, 0.97, 0.9
    buf = Buffer(t, n, 1, 1)
    rewards = rng.normal(size=(t, n)).astype(np.float32)
    values = rng.normal(size=(t, n)).astype(np.float32)
    dones = rng.random((t, n)) < 0.1
    everyone = np.arange(n)
    for s in range(t):
        buf.add(everyone, np.zeros((n, 1)), np.zeros((n, 1)), np.zeros(n), values[s])
        buf.finish(everyone, rewards[s], gamma, dones[s])
    last = rng.normal(size=n).astype(np.float32)
    adv, ret = buf.advantages(last, lam)
    for j in range(n):
        ref = reference_gae(rewards[:, j], values[:, j], dones[:, j], last[j], gamma, lam)
        np.testing.assert_allclose(adv[:, j], ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, adv + values, rtol=1e-6)


def test_gae_with_ragged_cells_and_per_cell_discounts():
    """The high level's buffer: env j writes its own number of cells with discounts gamma^k."""
    rng = np.random.default_rng(1)
    lam = 0.95
    lengths = [5, 1, 0, 8]
    buf = Buffer(10, len(lengths), 1, 1)
    streams = []
    for j, length in enumerate(lengths):
        r = rng.normal(size=length)
        v = rng.normal(size=length)
        k = rng.integers(1, 20, size=length)
        d = rng.random(length) < 0.3
        for s in range(length):
            idx = np.array([j])
            buf.add(idx, np.zeros((1, 1)), np.zeros((1, 1)), np.zeros(1), v[s:s + 1])
            buf.finish(idx, r[s:s + 1], 0.99 ** k[s:s + 1], d[s:s + 1])
        streams.append((r, v, k, d))
    last = rng.normal(size=len(lengths))
    adv, _ = buf.advantages(last, lam)
    for j, (r, v, k, d) in enumerate(streams):
        gae = 0.0
        for s in reversed(range(len(r))):
            nv = last[j] if s == len(r) - 1 else v[s + 1]
            nt = 0.0 if d[s] else 1.0
            disc = 0.99 ** k[s]
            gae = r[s] + disc * nv * nt - v[s] + disc * lam * nt * gae
            assert adv[s, j] == pytest.approx(gae, rel=1e-4, abs=1e-4)
    assert buf.valid_mask().sum() == sum(lengths)


def test_running_mean_std_matches_numpy():
    rng = np.random.default_rng(2)
    batches = [rng.normal(3.0, 2.0, size=(int(rng.integers(1, 50)), 4)) for _ in range(20)]
    rms = RunningMeanStd(4)
    for b in batches:
        rms.update(torch.as_tensor(b))
    allx = np.concatenate(batches)
    np.testing.assert_allclose(rms.mean.numpy(), allx.mean(0), rtol=1e-6)
    np.testing.assert_allclose(rms.var.numpy(), allx.var(0), rtol=1e-4)


def test_numpy_actor_matches_torch():
    cfg = PPOConfig(hidden=(32, 32, 32))
    ppo = PPO(7, 2, cfg, 4, 8)
    x = torch.randn(100, 7) * 3 + 1
    ppo.model.obs_rms.update(x)
    tensors = {f"low.model.{k}": v for k, v in ppo.model.state_dict().items()}
    actor = NumpyActor(tensors, "low.", "relu", True)
    with torch.no_grad():
        mean, _ = ppo.model.mean_and_log_std(ppo.model.normalize(x))
    np.testing.assert_allclose(actor(x.double().numpy()), mean.numpy(), rtol=1e-4, atol=1e-5)


def test_state_dependent_log_std_and_tanh_run():
    cfg = PPOConfig(hidden=(16,), activation="tanh", state_independent_log_std=False, init_log_std=-1.0)
    ppo = PPO(3, 2, cfg, 2, 4)
    _, a, logp, v = ppo.act(np.zeros((2, 3), np.float32))
    assert a.shape == (2, 2) and logp.shape == (2,) and v.shape == (2,)
    with torch.no_grad():
        _, log_std = ppo.model.mean_and_log_std(torch.zeros(1, 3))
    np.testing.assert_allclose(log_std.numpy(), -1.0, atol=0.05)


def test_numbers_written_as_text_are_read_as_numbers():
    cfg = TrainConfig.from_dict({"low": {"target_kl": "1e-2", "learning_rate": "3e-4"}})
    assert cfg.low.target_kl == 0.01 and cfg.low.learning_rate == 3e-4


def test_bad_ppo_settings_are_named():
    with pytest.raises(UserError, match="activation"):
        PPOConfig(activation="gelu").check()
    with pytest.raises(UserError, match="gamma"):
        PPOConfig(gamma=1.5).check()


# -- sub-goals -------------------------------------------------------------------------------------

def _obs_at(world: WorldConfig, x, y, heading, tx, ty, v=10.0):
    obs = np.zeros((1, world.observation_size()))
    obs[0, 0], obs[0, 1], obs[0, 2], obs[0, 3] = x / 1000, y / 600, v / world.max_speed_mps, heading / math.pi
    j = world.observation_layout()["target"].start
    obs[0, j], obs[0, j + 1] = tx / 1000, ty / 600
    return obs


def test_subgoal_geometry():
    world = WorldConfig()
    sg = SubgoalConfig(min_range_m=40, max_range_m=200, max_angle_deg=90)
    geo = SubgoalGeometry(world, (1000, 600), sg)
    obs = _obs_at(world, 100, 100, 0.0, 900, 100)
    # Action 0: straight at the target, at the middle distance.
    np.testing.assert_allclose(geo.subgoal(obs, np.zeros((1, 2))), [[220.0, 100.0]], atol=1e-6)
    # Full left turn and full range: 90 degrees left of the target bearing, 200 m away.
    np.testing.assert_allclose(geo.subgoal(obs, np.array([[1.0, 1.0]])), [[100.0, 300.0]], atol=1e-6)
    # Out of the arena: clipped to its edge.
    assert geo.subgoal(obs, np.array([[-1.0, 1.0]]))[0, 1] == sg.edge_margin_m
    # Capped at the target's distance.
    near = _obs_at(world, 850, 100, 0.0, 900, 100)
    np.testing.assert_allclose(geo.subgoal(near, np.array([[0.0, 1.0]])), [[900.0, 100.0]], atol=1e-6)
    # Features in the UAV's frame: heading north, a goal 100 m east is 100 m to the right.
    north = _obs_at(world, 100, 100, math.pi / 2, 900, 100)
    f = geo.features(north, np.array([[200.0, 100.0]]), np.array([5]))
    np.testing.assert_allclose(f[0], [0.0, -0.5, 0.5, 0.75], atol=1e-6)


def test_low_reward_uses_the_subgoal():
    world = WorldConfig()
    geo = SubgoalGeometry(world, (1000, 600), SubgoalConfig(reach_bonus=10.0))
    before = _obs_at(world, 100, 100, 0.0, 900, 500)
    after = _obs_at(world, 110, 100, 0.0, 900, 500)
    goal = np.array([[300.0, 100.0]])
    terms = np.array([[999.0, 0.5, 999.0, 0.0, -0.001]])  # app and mot toward the target are ignored
    r = geo.low_reward(before, after, goal, terms, np.array([False]))
    w = world.reward.weights
    expected = w["approach"] * 10 + w["safety"] * 0.5 + w["motion"] * 10 * 1.0 + w["outcome"] * -0.001
    assert r[0] == pytest.approx(expected, rel=1e-5)
    assert geo.low_reward(before, after, goal, terms, np.array([True]))[0] == pytest.approx(expected + 10, rel=1e-5)


# -- checkpoints ----------------------------------------------------------------------------------

def test_checkpoint_pair_round_trip_and_refusals(tmp_path):
    base = tmp_path / "ck"
    save_pair(base, {"a": torch.arange(5.0)}, {"kind": "policy"})
    tensors, meta = load_pair(base)
    assert torch.equal(tensors["a"], torch.arange(5.0)) and meta["kind"] == "policy"
    with pytest.raises(UserError, match="no such file"):
        load_pair(tmp_path / "missing")
    st = base.with_suffix(".safetensors")
    raw = bytearray(st.read_bytes())
    raw[-1] ^= 0xFF
    st.write_bytes(bytes(raw))
    with pytest.raises(UserError, match="does not match"):
        load_pair(base)
    base.with_suffix(".json").write_text("{not json")
    with pytest.raises(UserError, match="not valid JSON"):
        load_pair(base)
    base.with_suffix(".json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(UserError, match="not an hppo-uav checkpoint"):
        load_pair(base)


def tiny(algo: str, **kw) -> TrainConfig:
    small = PPOConfig(hidden=(32, 32), update_epochs=2, num_minibatches=2)
    high = PPOConfig(hidden=(16, 16), update_epochs=2, num_minibatches=2)
    args = dict(algo=algo, scenario="paper-5", total_steps=4 * 8 * 48, seed=3, num_envs=8, num_steps=48,
                low=small, high=high, checkpoint_every=1, torch_threads=1)
    args.update(kw)
    return TrainConfig(**args)


@pytest.mark.parametrize("algo", ["ppo", "hppo"])
def test_same_seed_same_metrics_and_resume_matches(tmp_path, algo):
    cfg = tiny(algo)
    Trainer(cfg, tmp_path / "a").run()
    Trainer(cfg, tmp_path / "b").run()
    drop = ("charts/SPS",)

    def table(path):
        import csv

        with open(path / "metrics.csv") as f:
            return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]

    rows_a = table(tmp_path / "a")
    assert len(rows_a) == 4 and rows_a == table(tmp_path / "b")
    # Killed after two iterations, then resumed: ends exactly where the uninterrupted run did.
    killed = Trainer(cfg, tmp_path / "c")

    def stop_at_two(step, row):
        if row["iteration"] == 2:
            killed.stop_requested = True

    with pytest.raises(Interrupted):
        killed.run(stop_at_two)
    assert json.loads((tmp_path / "c" / "checkpoint.json").read_text())["iteration"] == 2
    Trainer(cfg, tmp_path / "c", resume=True).run()
    assert table(tmp_path / "c") == rows_a
    pa, _ = load_pair(tmp_path / "a" / "policy")
    pc, _ = load_pair(tmp_path / "c" / "policy")
    assert pa.keys() == pc.keys()
    for k in pa:
        assert torch.equal(pa[k], pc[k]), k


def test_resume_refuses_another_configuration(tmp_path):
    cfg = tiny("ppo", total_steps=8 * 48)
    Trainer(cfg, tmp_path / "r").run()
    other = tiny("ppo", total_steps=8 * 48, seed=4)
    with pytest.raises(UserError, match=r"different configuration.*seed"):
        Trainer(other, tmp_path / "r", resume=True)


def test_non_finite_loss_stops_and_keeps_the_last_checkpoint(tmp_path):
    cfg = tiny("ppo")
    trainer = Trainer(cfg, tmp_path / "n")

    def poison(step, row):
        if row["iteration"] == 2:
            with torch.no_grad():
                trainer.low.model.critic[0].weight.fill_(float("nan"))

    with pytest.raises(NonFiniteError, match=r"critic\.0\.weight became non-finite"):
        trainer.run(poison)  # caught at the checkpoint of iteration 2
    meta = json.loads((tmp_path / "n" / "checkpoint.json").read_text())
    assert meta["iteration"] == 1
    # Poisoned between checkpoints: the next update names the loss that went bad.
    trainer.stop_requested = False
    with pytest.raises(NonFiniteError, match=r"value_loss|rollout returns"):
        trainer.run()
    meta = json.loads((tmp_path / "n" / "checkpoint.json").read_text())
    assert meta["iteration"] == 1
    tensors, _ = load_pair(tmp_path / "n" / "checkpoint")
    assert all(torch.isfinite(v).all() for k, v in tensors.items() if v.is_floating_point())


def test_trained_policy_flies_like_its_training_networks(tmp_path):
    """The numpy controller takes the same actions as the trainer's torch networks (mean action)."""
    cfg = tiny("hppo", total_steps=8 * 48)
    trainer = Trainer(cfg, tmp_path / "p")
    trainer.run()
    policy = TrainedPolicy.load(tmp_path / "p")
    obs = trainer.obs[:4].astype(np.float64)
    policy.reset()
    action = policy(obs)
    goal = trainer.geometry.subgoal(obs, _torch_mean(trainer.high.model, obs))
    low_obs = trainer.geometry.low_obs(obs, goal, np.zeros(4, np.int64))
    np.testing.assert_allclose(action, np.clip(_torch_mean(trainer.low.model, low_obs), -1, 1), atol=1e-4)


def _torch_mean(model, obs):
    with torch.no_grad():
        mean, _ = model.mean_and_log_std(model.normalize(torch.as_tensor(obs, dtype=torch.float32)))
    return mean.numpy()


@pytest.mark.parametrize("world", [{}, {"variant": "rich"}])  # rich: sin/cos heading among other options
def test_one_uav_fast_path_matches_the_batch_path(tmp_path, world):
    cfg = tiny("hppo", total_steps=8 * 48, world=world)
    trainer = Trainer(cfg, tmp_path / "f")
    trainer.run()
    fast, batch = TrainedPolicy.load(tmp_path / "f"), TrainedPolicy.load(tmp_path / "f")
    from hppo_uav.envs.single import ManeuverEnv

    env = ManeuverEnv("paper-5", config=fast.world)
    obs, _ = env.reset(seed=5)
    fast.reset()
    batch.reset()
    pair = np.zeros((2, obs.size))
    for _ in range(60):
        a_fast = fast(obs[None, :])
        pair[:] = obs
        a_batch = batch(pair)  # two rows: the batch path
        np.testing.assert_allclose(a_fast[0], a_batch[0], atol=1e-5)
        # One row and two rows may go through different BLAS kernels (by the input's width and by the
        # machine's CPU: on 2026-12-21's machine they differed in the 10th digit for the paper's
        # observation too), so the sub-goals agree to a tolerance rather than bit for bit.
        np.testing.assert_allclose(fast.goal[0], batch.goal[0], atol=1e-6)
        obs, _, term, trunc, _ = env.step(a_fast[0])
        if term or trunc:
            break


def test_a_target_near_the_edge_stays_a_reachable_subgoal():
    world = WorldConfig()
    geo = SubgoalGeometry(world, (1000, 600), SubgoalConfig(edge_margin_m=40))
    obs = _obs_at(world, 900, 500, 0.0, 985, 597)
    np.testing.assert_allclose(geo.subgoal(obs, np.array([[0.0, 1.0]])), [[985.0, 597.0]], atol=1e-3)
