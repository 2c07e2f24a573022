"""The training engine computes what the plain autograd PPO computes, bit for bit.

The oracle is the textbook form of the same update, written here with ``nn.Sequential`` forward
passes, ``torch.distributions.Normal`` and one ``loss.backward()`` (the form of CleanRL's
``ppo_continuous_action.py`` and of this project's learner before the engine was made faster).
The engine under test runs the networks through preallocated ``MLPPass`` buffers, gathers each
epoch's shuffled rollout once and samples without the distribution object; these tests pin that
none of it changes a single bit of what a seed gives.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
import torch
from torch import nn

from hppo_uav.learners.ppo import PPO, PPOConfig, RunningMeanStd
from hppo_uav.learners.train import TrainConfig, Trainer
from hppo_uav.world.scenario import PRESETS, Arena, FixedMap, Threat, draw_layouts, map_is_solvable, pack_generator


def reference_update(ppo: PPO, adv: np.ndarray, ret: np.ndarray, generator: torch.Generator) -> dict[str, float]:
    """The plain PPO update: a minibatch gathered by index, one autograd graph per minibatch."""
    cfg, buf, model = ppo.cfg, ppo.buffer, ppo.model
    mask = buf.valid_mask()
    n = int(mask.sum())
    b_obs, b_act = torch.as_tensor(buf.obs[mask]), torch.as_tensor(buf.actions[mask])
    b_logp, b_val = torch.as_tensor(buf.logprobs[mask]), torch.as_tensor(buf.values[mask])
    b_adv, b_ret = torch.as_tensor(adv[mask]), torch.as_tensor(ret[mask])
    mb_size = max(1, math.ceil(n / cfg.num_minibatches))
    clipfracs = []
    for _ in range(cfg.update_epochs):
        perm = torch.randperm(n, generator=generator)
        for start in range(0, n, mb_size):
            mb = perm[start:start + mb_size]
            mean, log_std = model.mean_and_log_std(b_obs[mb])
            dist = torch.distributions.Normal(mean, log_std.exp())
            new_logp = dist.log_prob(b_act[mb]).sum(-1)
            entropy = dist.entropy().sum(-1).mean()
            new_value = model.critic(b_obs[mb]).squeeze(-1)
            log_ratio = new_logp - b_logp[mb]
            ratio = log_ratio.exp()
            with torch.no_grad():
                clipfracs.append(((ratio - 1.0).abs() > cfg.clip_coef).float().mean().item())
            mb_adv = b_adv[mb]
            if cfg.norm_adv and len(mb) > 1:
                mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
            pg_loss = torch.max(-mb_adv * ratio, -mb_adv * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)).mean()
            if cfg.clip_vloss:
                v_clipped = b_val[mb] + (new_value - b_val[mb]).clamp(-cfg.clip_coef, cfg.clip_coef)
                v_loss = 0.5 * torch.max((new_value - b_ret[mb]).square(), (v_clipped - b_ret[mb]).square()).mean()
            else:
                v_loss = 0.5 * (new_value - b_ret[mb]).square().mean()
            loss = pg_loss - cfg.ent_coef * entropy + cfg.vf_coef * v_loss
            ppo.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.max_grad_norm > 0:
                nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm, foreach=True)
            ppo.optimizer.step()
    return {"value_loss": v_loss.item(), "policy_loss": pg_loss.item(), "entropy": entropy.item(),
            "clipfrac": float(np.mean(clipfracs))}


def filled_learner(cfg: PPOConfig, seed: int = 0, envs: int = 8, steps: int = 40, obs_dim: int = 7) -> PPO:
    """A learner whose buffer holds a rollout of random observations, some cells ending episodes."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    ppo = PPO(obs_dim, 2, cfg, envs, steps)
    everyone = np.arange(envs)
    for _ in range(steps):
        ppo.buffer.add(everyone, *ppo.act(rng.normal(size=(envs, obs_dim)).astype(np.float32)))
        ppo.buffer.finish(everyone, rng.normal(size=envs), cfg.gamma, rng.random(envs) < 0.05)
    return ppo


CONFIGS = {
    "default": PPOConfig(hidden=(64, 64, 64)),
    "tanh, state-dependent std, entropy bonus": PPOConfig(hidden=(32, 48), activation="tanh",
                                                          state_independent_log_std=False, ent_coef=0.01),
    "no value clipping, no gradient clipping, ragged minibatches": PPOConfig(
        hidden=(32,), clip_vloss=False, max_grad_norm=0.0, num_minibatches=3, norm_adv=False),
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_update_equals_the_plain_autograd_update(name):
    engine = filled_learner(CONFIGS[name])
    oracle = filled_learner(CONFIGS[name])  # the same seed: the same weights, statistics and rollout
    bootstrap = np.linspace(-1.0, 1.0, engine.buffer.num_envs).astype(np.float32)
    adv, ret = oracle.buffer.advantages(bootstrap, oracle.cfg.gae_lambda)
    expected = reference_update(oracle, adv, ret, torch.Generator().manual_seed(5))
    got = engine.update(bootstrap, torch.Generator().manual_seed(5))
    for key, value in expected.items():
        assert got[key] == value, key
    for (key, p), q in zip(engine.model.named_parameters(), oracle.model.parameters(), strict=True):
        assert torch.equal(p, q), key
    for a, b in zip(engine.optimizer.state.values(), oracle.optimizer.state.values(), strict=True):
        assert torch.equal(a["exp_avg_sq"], b["exp_avg_sq"])


@pytest.mark.parametrize("name", list(CONFIGS))
def test_acting_equals_sampling_the_distribution(name):
    ppo = filled_learner(CONFIGS[name], seed=1)
    model = ppo.model
    rms = RunningMeanStd(7)
    rms.load_state_dict(model.obs_rms.state_dict())
    obs = np.random.default_rng(2).normal(3.0, 2.0, size=(5, 7)).astype(np.float32)
    torch.manual_seed(9)
    xn, action, logp, value = ppo.act(obs)
    # The oracle: the running statistics' torch formula, then Normal.sample and Normal.log_prob.
    with torch.no_grad():
        x = torch.as_tensor(obs).to(torch.float64)
        delta = x.mean(0) - rms.mean
        total = rms.count + x.shape[0]
        new_mean = rms.mean + delta * x.shape[0] / total
        n = x.shape[0]
        m2 = rms.var * rms.count + x.var(0, unbiased=False) * n + delta.square() * rms.count * n / total
        assert torch.equal(model.obs_rms.mean, new_mean)
        assert torch.equal(model.obs_rms.var, m2 / total)
        assert torch.equal(model.obs_rms.count, total)
        xn_ref = model.normalize(torch.as_tensor(obs))
        torch.manual_seed(9)
        dist = model.dist(xn_ref)
        a_ref = dist.sample()
        assert np.array_equal(xn, xn_ref.numpy())
        assert np.array_equal(action, a_ref.numpy())
        assert np.array_equal(logp, dist.log_prob(a_ref).sum(-1).numpy())
        assert np.array_equal(value, model.value(xn_ref).numpy())
        assert np.array_equal(ppo.value(obs), model.value(model.normalize(torch.as_tensor(obs))).numpy())


def test_running_statistics_of_an_empty_batch_stay():
    rms = RunningMeanStd(3)
    rms.update(torch.zeros(0, 3))
    assert float(rms.count) == pytest.approx(1e-4) and torch.equal(rms.mean, torch.zeros(3, dtype=torch.float64))


def _run_digest(tmp_path, **kw) -> tuple[list[dict], str]:
    small = PPOConfig(hidden=(32, 32), update_epochs=2, num_minibatches=2)
    cfg = TrainConfig(algo="hppo", scenario="paper-5", total_steps=2 * 8 * 24, seed=4, num_envs=8, num_steps=24,
                      low=small, high=PPOConfig(hidden=(16, 16), update_epochs=2, num_minibatches=2),
                      torch_threads=2, **kw)
    rows: list[dict] = []
    trainer = Trainer(cfg, tmp_path)
    trainer.run(lambda step, row: rows.append({k: v for k, v in row.items() if k != "charts/SPS"}))
    digest = hashlib.sha256()
    for learner in (trainer.low, trainer.high):
        for value in learner.model.state_dict().values():
            digest.update(value.numpy().tobytes())
    return rows, digest.hexdigest()


def test_the_rollout_thread_count_changes_nothing(tmp_path):
    one = _run_digest(tmp_path / "one", rollout_threads=1)
    same = _run_digest(tmp_path / "same", rollout_threads=0)
    assert one[1] == same[1]
    assert str(one[0]) == str(same[0])  # NaN-safe comparison of the metric rows


def _layout_digest(preset: str) -> str:
    spec = PRESETS[preset]
    n, k = 16, spec.n_threats
    arrays = (np.zeros((n, 2)), np.zeros(n), np.zeros(n), np.zeros((n, 2)), np.zeros((n, k, 2)),
              np.zeros((n, k, 2)), np.zeros((n, k)))
    rngs = [np.random.default_rng(s) for s in range(n)]
    stats = np.zeros(3, dtype=np.int64)
    digest = hashlib.sha256()
    for _ in range(4):
        draw_layouts(rngs, np.arange(n), pack_generator(spec, 10.0), *arrays, stats, preset)
        for a in arrays:
            digest.update(np.round(a, 6).tobytes())
    digest.update(stats.tobytes())
    return digest.hexdigest()[:16]


@pytest.mark.parametrize("preset, expected", [("paper-5", "0a9469a04d874625"), ("paper-15", "961177f20db1a603")])
def test_a_seed_gives_the_layouts_it_always_gave(preset, expected):
    """Digests of 4 successive layouts of 16 seeded sub-envs, made by the generator before the path
    check learned to stop early: a faster check must accept and reject the very same draws."""
    assert _layout_digest(preset) == expected


def test_a_blocked_column_only_closes_the_way_between_start_and_target():
    # A wall from edge to edge at x = 500 closes the way; the same wall at x = 5, behind the start
    # (x = 50), does not: no path needs to cross it.
    wall = [Threat(x, float(y), 25.0) for x in (500.0,) for y in np.arange(0.0, 601.0, 40.0)]
    behind = [Threat(5.0, float(y), 25.0) for y in np.arange(0.0, 601.0, 40.0)]
    closed = FixedMap((50.0, 300.0), (950.0, 300.0), static_threats=tuple(wall), arena=Arena())
    open_ = FixedMap((50.0, 300.0), (950.0, 300.0), static_threats=tuple(behind), arena=Arena())
    assert not map_is_solvable(closed)
    assert map_is_solvable(open_)


def _bench_train():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_train.py"
    spec = importlib.util.spec_from_file_location("bench_train", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("algo", ["ppo", "hppo"])
def test_the_training_benchmark_times_each_phase_of_both_learners(tmp_path, algo):
    """benchmarks/bench_train.py overrides the trainer's collection and update: it must keep up
    with their signatures (it once crashed on H-PPO) and time one of each per iteration."""
    bench = _bench_train()
    small = PPOConfig(hidden=(16,), update_epochs=1, num_minibatches=2)
    cfg = TrainConfig(algo=algo, scenario="paper-5", total_steps=3 * 4 * 24, seed=0, num_envs=4, num_steps=24,
                      low=small, high=PPOConfig(hidden=(8,), update_epochs=1), torch_threads=1)
    trainer = bench.PhaseTimedTrainer(cfg, tmp_path)
    ends: list[float] = []
    trainer.run(lambda step, row: ends.append(bench.time.perf_counter()))
    assert len(ends) == len(trainer.collect_s) == len(trainer.update_s) == len(trainer.matmul_gflops) == 3
    for j in range(1, 3):
        assert 0 < trainer.collect_s[j] + trainer.update_s[j] < ends[j] - ends[j - 1]
    assert all(wall > 0 and cpu > 0 for wall, cpu in trainer.matmul_gflops)
    # One 16-wide hidden layer: forward, weight gradient and (past the first layer) input gradient,
    # 2 FLOPs per multiply-add, actor (d -> 16 -> 2) and critic (d -> 16 -> 1), 96 samples, one epoch.
    d = trainer.low.model.obs_dim
    per_sample = 2 * ((16 * d + 32) * 2 + 32) + 2 * ((16 * d + 16) * 2 + 16)
    assert bench.update_flops(trainer) == per_sample * 96
