"""The recurrent (GRU) policy: numpy against torch, resets on done, the chunked update, a memory
task, checkpoints and policy files, refusals."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from hppo_uav.errors import UserError
from hppo_uav.learners.checkpoint import load_pair
from hppo_uav.learners.policy import NumpyActor, TrainedPolicy
from hppo_uav.learners.ppo import PPO, PPOConfig
from hppo_uav.learners.train import Interrupted, TrainConfig, Trainer

GRU = PPOConfig(hidden=(32, 32), recurrent="gru", recurrent_size=16, bptt_steps=8, update_epochs=2,
                num_minibatches=2)


def _learner(cfg: PPOConfig = GRU, obs_dim: int = 7, envs: int = 4, steps: int = 20, seed: int = 0) -> PPO:
    torch.manual_seed(seed)
    ppo = PPO(obs_dim, 2, cfg, envs, steps)
    with torch.no_grad():  # biases and normaliser away from their zero / unit start
        for p in ppo.model.parameters():
            p.add_(0.1 * torch.randn_like(p))
        ppo.model.obs_rms.mean.normal_()
        ppo.model.obs_rms.var.uniform_(0.5, 2.0)
    return ppo


def _numpy_actor(ppo: PPO) -> NumpyActor:
    tensors = {f"low.model.{k}": v for k, v in ppo.model.state_dict().items() if not k.startswith("critic.")}
    return NumpyActor(tensors, "low.", "relu", True)


def _torch_means(ppo: PPO, obs: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """The actor's means along sequences obs (L, B, D) from a zero state, reset where starts."""
    model = ppo.model
    with torch.no_grad():
        x = model.normalize(torch.as_tensor(obs, dtype=torch.float32))
        h0 = torch.zeros(obs.shape[1], model.rnn.hidden_size)
        feat = model.sequence(x, h0, torch.as_tensor(starts))
        return model.mean_and_log_std(feat)[0].numpy()


def test_numpy_gru_equals_the_torch_forward():
    ppo = _learner()
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(30, 3, 7)).astype(np.float32) * 3
    starts = np.zeros((30, 3), np.bool_)
    ref = _torch_means(ppo, obs, starts)
    actor = _numpy_actor(ppo)
    assert actor.memory_size == 16
    h = np.zeros((3, 16), np.float32)
    for t in range(30):
        out, h = actor.step(obs[t], h)
        np.testing.assert_allclose(out, ref[t], atol=1e-5, rtol=0)
    with pytest.raises(TypeError, match="hidden state"):
        actor(obs[0])


def test_a_reset_in_the_middle_gives_two_separate_sequences():
    ppo = _learner()
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(12, 2, 7)).astype(np.float32)
    starts = np.zeros((12, 2), np.bool_)
    starts[5, 0] = True  # env 0's second episode begins at step 5; env 1 flies on
    joined = _torch_means(ppo, obs, starts)
    first = _torch_means(ppo, obs[:5], starts[:5])
    second = _torch_means(ppo, obs[5:], starts[5:])
    # (equal up to the matrix products' rounding, which depends on how many rows they multiply)
    np.testing.assert_allclose(joined[:5], first, atol=1e-6, rtol=0)
    np.testing.assert_allclose(joined[5:, 0], second[:, 0], atol=1e-6, rtol=0)
    assert not np.allclose(joined[5:, 1], second[:, 1])  # without the reset the state carries on
    # The rollout's acting: Memory.reset on done starts the next step from zero, as a fresh memory does.
    ppo2 = _learner(envs=2)
    mem = ppo2.memory()
    for t in range(5):
        ppo2.act(obs[t], update_stats=False, memory=mem)
        ppo2.buffer.finish(np.arange(2), np.zeros(2), 0.99, np.array([t == 4, False]))
    mem.reset(np.array([True, False]))
    assert mem.start.tolist() == [True, False] and not mem.h[0].any() and mem.h[1].any()


def test_the_chunked_update_recomputes_the_rollouts_log_probabilities():
    """Episodes end inside chunks, the rollout (20 steps) is no multiple of bptt_steps (8): the update's
    chunks, their recorded start states and the resets inside them must reproduce every cell's
    log-probability, so with a negligible step size the ratio stays 1 (approx KL ~ 0, no clipping)."""
    cfg = PPOConfig(hidden=(32, 32), recurrent="gru", recurrent_size=16, bptt_steps=8, update_epochs=1,
                    num_minibatches=3, learning_rate=1e-12, max_grad_norm=0.0)
    ppo = _learner(cfg, envs=5, steps=20)
    rng = np.random.default_rng(2)
    mem, everyone = ppo.memory(), np.arange(5)
    for _ in range(2):  # two rollouts: the second starts from the state the first left
        for _t in range(20):
            xn, a, logp, v = ppo.act(rng.normal(size=(5, 7)).astype(np.float32), memory=mem)
            ppo.buffer.add(everyone, xn, a, logp, v)
            done = rng.random(5) < 0.15
            ppo.buffer.finish(everyone, rng.normal(size=5).astype(np.float32), 0.99, done)
            mem.reset(done)
        assert ppo.seq_start[1:].any() and ppo.seq_h[8].any()  # resets inside; chunk 2 starts mid-flight
        m = ppo.update(ppo.value(rng.normal(size=(5, 7)), mem.h), torch.Generator().manual_seed(0))
        assert m["samples"] == 100 and m["clipfrac"] == 0.0
        assert abs(m["approx_kl"]) < 1e-6 and abs(m["old_approx_kl"]) < 1e-5


class CueEnv(gym.Env):
    """A cue (+1 or -1) shown at step 0 only; at the last of 4 steps the action is paid -|a - cue|.
    The last observation is the same for both cues, so a feed-forward policy scores 50 % at best."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    LENGTH = 4

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.cue = 0, float(self.np_random.choice([-1.0, 1.0]))
        return self._obs(), {}

    def _obs(self):
        return np.array([self.cue if self.t == 0 else 0.0, self.t / (self.LENGTH - 1)], np.float32)

    def step(self, action):
        last = self.t == self.LENGTH - 1
        reward = -abs(float(action[0]) - self.cue) if last else 0.0
        self.t += 1
        return self._obs(), reward, last, False, {}


def _cue_accuracy(tensors: dict[str, torch.Tensor], recurrent: bool) -> float:
    actor = NumpyActor(tensors, "low.", "tanh", True)
    hits = 0
    for cue in (-1.0, 1.0):
        h = np.zeros((1, actor.memory_size), np.float32)
        for t in range(CueEnv.LENGTH):
            obs = np.array([[cue if t == 0 else 0.0, t / (CueEnv.LENGTH - 1)]], np.float32)
            out = actor.step(obs, h)[0] if recurrent else actor(obs)
            if recurrent:
                h = actor.step(obs, h)[1]
        hits += int(np.sign(out[0, 0]) == cue)
    return hits / 2


def test_the_gru_solves_a_memory_task_that_a_feed_forward_policy_cannot(tmp_path):
    gym.register("HppoTestCue-v0", entry_point=CueEnv)
    try:
        scores = {}
        for kind in ("none", "gru"):
            low = PPOConfig(hidden=(32,), activation="tanh", recurrent=kind, recurrent_size=16, bptt_steps=8,
                            learning_rate=3e-3, gamma=0.9, init_log_std=-0.5, num_minibatches=2, update_epochs=4,
                            vf_coef=0.5)
            cfg = TrainConfig(algo="ppo", env_id="HppoTestCue-v0", total_steps=16 * 32 * 12, num_envs=16,
                              num_steps=32, low=low, reward_scale=1.0, checkpoint_every=100, torch_threads=1)
            trainer = Trainer(cfg, tmp_path / kind)
            row = trainer.run()
            scores[kind] = (_cue_accuracy(trainer._model_tensors(), kind == "gru"), row["charts/episodic_return"])
    finally:
        gym.registry.pop("HppoTestCue-v0", None)
    assert scores["none"][0] == 0.5 and scores["none"][1] < -0.8  # it cannot tell the cues apart
    assert scores["gru"][0] == 1.0 and scores["gru"][1] > -0.5, scores


def tiny(algo: str, **kw) -> TrainConfig:
    args = dict(algo=algo, scenario="paper-5", total_steps=4 * 8 * 24, seed=3, num_envs=8, num_steps=24,
                low=GRU, high=PPOConfig(hidden=(16, 16), update_epochs=2, num_minibatches=2), checkpoint_every=1,
                torch_threads=1)
    args.update(kw)
    return TrainConfig(**args)


def _table(path):
    with open(path / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k != "charts/SPS"} for r in csv.DictReader(f)]


@pytest.mark.parametrize("algo", ["ppo", "hppo"])
def test_checkpoint_round_trip_resume_and_the_policy_file(tmp_path, algo):
    cfg = tiny(algo)
    Trainer(cfg, tmp_path / "a").run()
    killed = Trainer(cfg, tmp_path / "c")
    with pytest.raises(Interrupted):  # as SIGTERM after the second iteration
        killed.run(lambda step, row: setattr(killed, "stop_requested", row["iteration"] == 2))
    tensors, _ = load_pair(tmp_path / "c" / "checkpoint")
    assert tensors["memory.h"].shape == (8, 16) and tensors["memory.h"].abs().sum() > 0
    resumed = Trainer(cfg, tmp_path / "c", resume=True)
    assert np.array_equal(resumed.memory.h, killed.memory.h)
    resumed.run()
    assert _table(tmp_path / "c") == _table(tmp_path / "a")
    pa, meta = load_pair(tmp_path / "a" / "policy")
    pc, _ = load_pair(tmp_path / "c" / "policy")
    assert pa.keys() == pc.keys() and "low.model.rnn.weight_hh" in pa
    assert all(torch.equal(pa[k], pc[k]) for k in pa)
    assert meta["config"]["low"]["recurrent"] == "gru"
    # The policy file flies as the training network does, its state reset at each episode start.
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import evaluate

    policy = TrainedPolicy.load(tmp_path / "a")
    assert policy.recurrent
    env = ManeuverEnv("paper-5", config=policy.world)
    first = evaluate(env, policy, 3, seed=7)
    again = evaluate(env, policy, 3, seed=7)  # resets make the flights independent of what came before
    assert first.per_episode == again.per_episode
    if algo == "ppo":
        model = resumed.low.model
        obs, _ = env.reset(seed=7)
        policy.reset()
        h = torch.zeros(1, 16)
        with torch.no_grad():
            for _ in range(25):
                feat, h = model.features(model.normalize(torch.as_tensor(obs[None], dtype=torch.float32)), h)
                want = model.mean_and_log_std(feat)[0].clamp(-1, 1).numpy()
                got = policy(obs)
                np.testing.assert_allclose(got, want, atol=1e-5)
                obs, _, term, trunc, _ = env.step(got[0])
                if term or trunc:
                    break


def test_bad_recurrent_settings_are_refused(tmp_path):
    with pytest.raises(UserError, match=r"low\.recurrent must be one of none, gru"):
        tiny("ppo", low=PPOConfig(recurrent="lstm")).check()
    with pytest.raises(UserError, match=r"low\.recurrent_size must be an integer >= 1"):
        tiny("ppo", low=PPOConfig(recurrent="gru", recurrent_size=0)).check()
    with pytest.raises(UserError, match=r"high\.recurrent: only the low level"):
        tiny("hppo", high=PPOConfig(recurrent="gru")).check()
    cfg = TrainConfig.from_dict({"low": {"recurrent": "gru", "recurrent_size": "8"}})
    assert cfg.low.memory_size == 8


def test_a_recurrent_policy_file_is_checked(tmp_path):
    Trainer(tiny("ppo", total_steps=8 * 24), tmp_path / "r").run()
    tensors, meta = load_pair(tmp_path / "r" / "policy")
    ff = json.loads(json.dumps(meta))
    ff["config"]["low"]["recurrent"] = "none"
    with pytest.raises(UserError, match="recurrent low level that the JSON"):
        TrainedPolicy(tensors, ff, "r")
    wide = json.loads(json.dumps(meta))
    wide["config"]["low"]["recurrent_size"] = 32
    with pytest.raises(UserError, match="recurrent_size 32"):
        TrainedPolicy(tensors, wide, "r")


def test_a_batch_resets_only_the_rows_whose_episode_ended(tmp_path):
    Trainer(tiny("ppo", total_steps=8 * 24), tmp_path / "r").run()
    policy = TrainedPolicy.load(tmp_path / "r")
    rng = np.random.default_rng(4)
    obs = rng.uniform(0, 1, (6, 3, policy.expected_observation_size()))
    alone = TrainedPolicy.load(tmp_path / "r")
    for t in range(6):
        if t == 3:
            policy.reset(np.array([False, True, False]))  # row 1's episode ended: it starts afresh
            alone.reset()
        got = policy(obs[t])
        if t >= 3:  # row 1 flies as a policy that has seen only steps 3.. of it
            np.testing.assert_allclose(got[1], alone(obs[t, 1:2])[0], atol=1e-6)
    assert not np.allclose(got[0], alone(obs[5, 0:1])[0])
