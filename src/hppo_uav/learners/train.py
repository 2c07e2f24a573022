"""Training of flat PPO and H-PPO on the batched world (and flat PPO on any Gymnasium task).

One loop, read top to bottom: collect ``num_steps`` steps from ``num_envs`` envs, update, log,
checkpoint. Flat PPO is one :class:`~hppo_uav.learners.ppo.PPO`; H-PPO (paper Algorithm 1) is two:
the high level picks a sub-goal for each env every M steps (or sooner, when the sub-goal is reached
or the episode ends) and the low level flies to it every step. Both are updated every iteration.

Run folder: ``config.json`` (the whole configuration), ``metrics.csv`` and ``tb/`` (TensorBoard,
CleanRL's metric names), ``checkpoint.{safetensors,json}`` (everything needed to resume exactly),
``policy.{safetensors,json}`` (the trained policy, written at the end).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import signal
import subprocess
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from hppo_uav.envs.vector import CRITIC_THREAT_FEATURES, ManeuverVectorEnv
from hppo_uav.errors import UserError
from hppo_uav.files import atomic_path, write_atomic
from hppo_uav.learners import ALGOS
from hppo_uav.learners.checkpoint import check_shapes, load_pair, save_pair
from hppo_uav.learners.curriculum import Curriculum
from hppo_uav.learners.ppo import PPO, Memory, NonFiniteError, PPOConfig
from hppo_uav.learners.subgoals import SUBGOAL_FEATURES, SubgoalConfig, SubgoalGeometry, SubgoalState
from hppo_uav.settings import coerce as _coerce
from hppo_uav.threads import limit_threads, torch_threads
from hppo_uav.world.config import world_overrides
from hppo_uav.world.physics import EVENT_NAMES, TERM_NAMES
from hppo_uav.world.scenario import PRESETS, load_scenario, scenario_to_dict


def _high_default() -> PPOConfig:
    # A quiet start: std 0.2 keeps the first sub-goals within about 25 degrees of the target bearing
    # (at -0.5 the high level's noise alone scatters sub-goals by +-70 degrees; see the ablation).
    # Its own settings throughout: the low level's defaults (PPOConfig) are tuned for the low level.
    return PPOConfig(hidden=(64, 64, 64), learning_rate=3e-4, num_minibatches=4, init_log_std=-1.6,
                     clip_vloss=True, update_epochs=4, vf_coef=0.5)


@dataclass
class TrainConfig:
    """Everything a training run depends on; saved as the run's ``config.json``."""

    algo: str = "hppo"
    """hppo (two levels, paper Algorithm 1) or ppo (flat, one 3 x 256 level)."""
    scenario: str = "paper-5"
    """Preset name or scenario YAML for the UAV world."""
    env_id: str | None = None
    """A Gymnasium id (e.g. Pendulum-v1) to train flat PPO on instead of the UAV world."""
    world: dict[str, Any] = field(default_factory=dict)
    """WorldConfig overrides, e.g. {"max_speed_mps": 20} (Fig. 15) or {"variant": "rich"}."""
    total_steps: int = 300_000
    """Environment steps to train for (all envs together)."""
    seed: int = 0
    """Seeds the networks, the sampling and the training layouts (spawned per env, never overlapping)."""
    num_envs: int = 32
    """Parallel environments in the batch."""
    num_steps: int = 128
    """Steps per env per iteration (the rollout length)."""
    reward_scale: float = 0.1
    """Rewards are multiplied by this before learning (the paper's rewards reach +-30 in one step)."""
    norm_reward: bool = False
    """Divide rewards by the running deviation of the discounted return (Gymnasium NormalizeReward)."""
    low: PPOConfig = field(default_factory=PPOConfig)
    """The low level of H-PPO, or flat PPO's only level (3 x 256, ReLU)."""
    high: PPOConfig = field(default_factory=_high_default)
    """The high level of H-PPO (3 x 64, ReLU; paper section 3.3)."""
    subgoals: SubgoalConfig = field(default_factory=SubgoalConfig)
    """Sub-goal geometry and rewards of H-PPO."""
    low_pretrain_steps: int = 0
    """H-PPO: for the first this many steps (part of total_steps) the high level sets uniformly random
    sub-goals and is not updated, so the low level learns to fly to sub-goals before the high level
    relies on it (pretraining the low level, as h-baselines and HAC recommend)."""
    checkpoint_every: int = 10
    """Write a checkpoint every this many iterations (and on SIGINT / SIGTERM, and at the end)."""
    torch_threads: int = 0
    """Threads of torch and of the world's numba kernels (hppo_uav.threads.limit_threads; 0: their defaults)."""
    rollout_threads: int = 1
    """Torch threads while collecting (0: as torch_threads). One row per env is a small batch: one
    thread is about as fast as two and never waits for a core another process holds."""
    curriculum: str = ""
    """Training layouts in stages, ``SCENARIO:SHARE,...,SCENARIO`` (e.g. ``paper-5:0.3,paper-10:0.3,paper-15``):
    each stage's generator for its share of total_steps, the last for the rest (learners/curriculum.py,
    docs/curriculum.md). Empty: every layout from ``scenario``, which names the run either way."""
    train_shield: bool = False
    """Flat PPO: train behind the safety shield (controllers/shield.py at its defaults: the recovery check, 16
    steps): before each step every env's action is judged, a vetoed one is replaced by the shield's
    choice, and that step's reward gets ``shield_penalty``. The learner keeps its own action in its
    buffer, so it is paid the penalty for the vetoed action rather than the crash. The policy saved is
    the learner alone: it is flown without the shield unless one is asked for (evaluate --shield).
    docs/sensing.md, "Training behind the shield"."""
    shield_penalty: float = -50.0
    """With ``train_shield``: the reward added for each replaced action, in the world's units (before
    ``reward_scale``; a collision pays -50). It adds to that step's own reward, a collision's or an
    exit's included when the shield's choice could not avoid one."""
    shield_ends: bool = False
    """With ``train_shield``: a replaced action also ends the episode there (terminated, the penalty
    its last reward, the env reset), as if the veto were a collision: the learner meets the danger
    that many steps earlier and never leans on the shield's rescue. Counted as ``events/shield_end``."""

    def check(self) -> None:
        if self.algo not in ALGOS:
            raise UserError(f"algo must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        if self.env_id is not None and self.algo != "ppo":
            raise UserError("env_id (a Gymnasium task) trains flat PPO only: use algo ppo")
        if self.seed < 0:
            raise UserError(f"seed must be >= 0, got {self.seed}")
        if self.seed >= 2**32:
            raise UserError(f"seed must be < 2**32, got {self.seed}")
        if not self.reward_scale > 0:
            raise UserError(f"reward_scale must be > 0, got {self.reward_scale}")
        if self.low_pretrain_steps < 0:
            raise UserError(f"low_pretrain_steps must be >= 0, got {self.low_pretrain_steps}")
        if self.rollout_threads < 0:
            raise UserError(f"rollout_threads must be >= 0, got {self.rollout_threads}")
        for name in ("total_steps", "num_envs", "num_steps", "checkpoint_every"):
            if int(getattr(self, name)) < 1:
                raise UserError(f"{name} must be >= 1, got {getattr(self, name)}")
        self.low.check("low")
        self.high.check("high")
        if self.high.recurrent != "none":
            raise UserError("high.recurrent: only the low level (or flat PPO) can be recurrent; the high level "
                            "decides once per sub-goal interval (use low.recurrent=gru)")
        if self.low.critic_threats and (self.algo != "ppo" or self.env_id is not None):
            raise UserError("low.critic_threats: the asymmetric critic is built for flat PPO on the UAV world "
                            "(algo ppo, no env_id)")
        if self.high.critic_threats:
            raise UserError("high.critic_threats: the asymmetric critic is built for flat PPO (low.critic_threats)")
        self.subgoals.check()
        if self.curriculum:
            if self.env_id is not None:
                raise UserError("curriculum draws UAV layouts: it cannot go with env_id")
            Curriculum.parse(self.curriculum)
        if self.shield_ends and not self.train_shield:
            raise UserError("shield_ends needs train_shield=true")
        if self.train_shield and self.algo != "ppo":
            raise UserError("train_shield: built for flat PPO (algo ppo); H-PPO's low level earns its own reward, "
                            "which the shield's penalty does not reach")
        if self.train_shield and self.env_id is not None:
            raise UserError("train_shield: the shield flies the UAV world; it cannot go with env_id")
        if not math.isfinite(self.shield_penalty):
            raise UserError(f"shield_penalty must be a finite number, got {self.shield_penalty}")

    def suspect_settings(self) -> list[str]:
        """Settings that are legal but probably not meant (Stable-Baselines3 warns of the same kind),
        each as one line saying why. The Trainer issues them as SuspectSettingWarning."""
        out = []
        n = self.batch_steps
        mb = max(1, math.ceil(n / self.low.num_minibatches))
        if n % mb:
            level = "low" if self.algo == "hppo" else "flat PPO"
            out.append(f"{level}: the last minibatch holds {n % mb} of {mb} samples (num_envs x num_steps = {n} "
                       f"split into low.num_minibatches = {self.low.num_minibatches}): its gradient step is "
                       "noisier than the others; a multiple of num_minibatches avoids it")
        if self.algo == "hppo" and self.num_steps < self.subgoals.interval:
            out.append(f"num_steps = {self.num_steps} is shorter than subgoals.interval = {self.subgoals.interval}: "
                       "most sub-goal intervals span two rollouts, so each high-level update sees few finished "
                       "intervals")
        if self.algo == "hppo" and self.low_pretrain_steps >= self.total_steps:
            out.append(f"low_pretrain_steps = {self.low_pretrain_steps:,} >= total_steps = {self.total_steps:,}: "
                       "every step is pretraining with random sub-goals, so the high level is never trained")
        return out

    @property
    def batch_steps(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def iterations(self) -> int:
        return math.ceil(self.total_steps / self.batch_steps)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values (tuples become lists), as saved in config.json."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "config") -> TrainConfig:
        return _build(cls, data, where)


def _build(cls, data: Any, where: str):
    if not isinstance(data, dict):
        raise UserError(f"{where}: expected a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise UserError(f"{where}: unknown setting {unknown[0]!r} (known: {', '.join(fields)})")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        default = getattr(cls(), name)
        if dataclasses.is_dataclass(default):
            kwargs[name] = _build(type(default), value, f"{where}.{name}")
        elif name == "world":
            kwargs[name] = world_overrides(value, f"{where}.world")
        else:
            kwargs[name] = _coerce(value, default, f"{where}.{name}")
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise UserError(f"{where}: {exc}") from None


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


class RewardNormalizer:
    """Gymnasium's NormalizeReward: scale by the running deviation of each env's discounted return."""

    def __init__(self, num_envs: int, gamma: float) -> None:
        self.gamma = gamma
        self.ret = np.zeros(num_envs)
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def __call__(self, reward: np.ndarray, done: np.ndarray) -> np.ndarray:
        self.ret = self.ret * self.gamma + reward
        b_mean, b_var, n = float(self.ret.mean()), float(self.ret.var()), len(self.ret)
        delta, total = b_mean - self.mean, self.count + n
        self.mean += delta * n / total
        self.var = (self.var * self.count + b_var * n + delta**2 * self.count * n / total) / total
        self.count = total
        self.ret[done] = 0.0
        return reward / math.sqrt(self.var + 1e-8)


class Interrupted(Exception):
    """SIGINT or SIGTERM arrived; the trainer saved a checkpoint at the end of the iteration."""


METRIC_KEYS = ("value_loss", "policy_loss", "entropy", "old_approx_kl", "approx_kl", "clipfrac",
               "explained_variance")


class SuspectSettingWarning(UserWarning):
    """A setting that is legal but probably not meant (``TrainConfig.suspect_settings``)."""


class Trainer:
    """Trains one configuration into one run folder; ``resume=True`` continues its checkpoint."""

    def __init__(self, cfg: TrainConfig, out_dir: str | Path, resume: bool = False) -> None:
        cfg.check()
        for why in cfg.suspect_settings():
            warnings.warn(why, SuspectSettingWarning, stacklevel=2)
        self.cfg = cfg
        self.out = Path(out_dir)
        self.hier = cfg.algo == "hppo"
        if cfg.torch_threads > 0:
            limit_threads(cfg.torch_threads)
        torch.manual_seed(cfg.seed)
        self.gen = torch.Generator().manual_seed(cfg.seed + 1)
        self.pretrain_rng = np.random.default_rng(cfg.seed + 2)
        env_seeds = [int(s) for s in np.random.SeedSequence(cfg.seed).generate_state(cfg.num_envs)]
        self.env, self.world = self._make_env(env_seeds)
        self.shield = None
        """With ``train_shield``: the shield's judge over the training envs (controllers/shield.py)."""
        if cfg.train_shield:
            from hppo_uav.controllers.shield import BatchShield

            self.shield = BatchShield(self.env)
        self.obs, _ = self.env.reset(seed=env_seeds)
        obs_dim = int(np.prod(self.env.single_observation_space.shape))
        act_space = self.env.single_action_space
        self.act_low, self.act_high = act_space.low, act_space.high
        act_dim = int(np.prod(act_space.shape))
        n, t = cfg.num_envs, cfg.num_steps
        if self.hier:
            arena = self.env.scenario.arena
            self.geometry = SubgoalGeometry(self.world, (arena.length_m, arena.width_m), cfg.subgoals)
            self.low = PPO(obs_dim + SUBGOAL_FEATURES, act_dim, cfg.low, n, t, name="low ")
            # One more slot than steps: an interval left open by the last rollout sits in front.
            self.high: PPO | None = PPO(obs_dim, 2, cfg.high, n, t + 1, name="high ")
        else:
            k = cfg.low.critic_threats
            self.low = PPO(obs_dim, act_dim, cfg.low, n, t, critic_extra=k * CRITIC_THREAT_FEATURES)
            self.high = None
        self.carried = SubgoalState.zeros(n)
        """H-PPO's open sub-goal intervals, carried from rollout to rollout (``SubgoalState``)."""
        self.memory: Memory | None = self.low.memory() if self.low.recurrent else None
        """A recurrent low level's (or flat PPO's) hidden state per env, carried across rollouts."""
        self.reward_norm = RewardNormalizer(n, cfg.low.gamma) if cfg.norm_reward else None
        self.ep_return = np.zeros(n)
        self.ep_length = np.zeros(n, np.int64)
        self.iteration = 0
        self.global_step = 0
        self.stop_requested = False
        self.saving = False
        """True while a checkpoint is written: a signal then only asks to stop, never interrupts."""
        if resume:
            self._load_checkpoint()

    # -- set-up ----------------------------------------------------------------------------------
    def _make_env(self, seeds: list[int]):
        cfg = self.cfg
        self.curriculum: Curriculum | None = None
        if cfg.env_id is not None:
            try:
                env = gym.make_vec(cfg.env_id, num_envs=cfg.num_envs, vectorization_mode="sync",
                                   vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})
            except gym.error.Error as exc:
                raise UserError(f"env_id {cfg.env_id!r}: {exc}") from None
            for what, space in (("observation", env.single_observation_space), ("action", env.single_action_space)):
                if not isinstance(space, gym.spaces.Box):
                    env.close()
                    raise UserError(f"env_id {cfg.env_id!r}: PPO here needs a continuous (Box) {what} space, "
                                    f"got {type(space).__name__}")
            return env, None
        if cfg.curriculum:
            self.curriculum = Curriculum.parse(cfg.curriculum)
        scenario = self.curriculum.spec() if self.curriculum is not None else cfg.scenario
        env = ManeuverVectorEnv(cfg.num_envs, scenario, autoreset_mode=AutoresetMode.SAME_STEP,
                                critic_threats=cfg.low.critic_threats, **cfg.world)
        self._curriculum_stage(env, 0)
        return env, env.config

    def _curriculum_stage(self, env, steps_done: int) -> int:
        """Point the env's generator at the curriculum's stage for the steps done so far (from the
        next reset on); returns the stage (0 without a curriculum)."""
        if self.curriculum is None:
            return 0
        stage = self.curriculum.stage_at(steps_done / self.cfg.total_steps)
        env.set_generator_weights(self.curriculum.weights(stage))
        return stage

    # -- the loop ----------------------------------------------------------------------------------
    def run(self, progress: Callable[[int, dict[str, float]], None] | None = None) -> dict[str, float]:
        """Train to ``total_steps``; returns the last iteration's metrics. Raises Interrupted after
        saving a checkpoint if SIGINT/SIGTERM arrives, NonFiniteError (no checkpoint) on divergence."""
        cfg = self.cfg
        self.out.mkdir(parents=True, exist_ok=True)
        write_atomic(self.out / "config.json", json.dumps(cfg.to_dict(), indent=1) + "\n")
        # On resume TensorBoard hides the steps after the checkpoint's (its own point is kept).
        logger = MetricLogger(self.out, purge_step=self.global_step + 1 if self.iteration else None,
                              keep_iterations=self.iteration)
        old = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        row: dict[str, float] = {}
        try:
            while self.iteration < cfg.iterations:
                t0 = time.perf_counter()
                frac = 1.0 - self.iteration / cfg.iterations
                self.low.set_lr_fraction(frac)
                if self.high is not None:
                    self.high.set_lr_fraction(frac)
                stage = self._curriculum_stage(self.env, self.global_step)
                judged = (self.shield.interventions, self.shield.decisions) if self.shield is not None else None
                with torch_threads(cfg.rollout_threads):
                    if self.hier:
                        stats, end = self._collect_hier(self.carried.copy())
                    else:
                        stats, end = self._collect_flat(), None
                row, self.carried = self._update(stats, end if end is not None else self.carried)
                self.iteration += 1
                row["charts/SPS"] = cfg.batch_steps / (time.perf_counter() - t0)
                if self.curriculum is not None:
                    row["charts/curriculum_stage"] = stage
                if judged is not None:  # the share of this rollout's actions the shield replaced
                    row["charts/shield_replaced"] = ((self.shield.interventions - judged[0])
                                                     / max(1, self.shield.decisions - judged[1]))
                row["iteration"] = self.iteration
                row["global_step"] = self.global_step
                logger.write(row, self.global_step)
                if progress is not None:
                    progress(self.global_step, row)
                if self.stop_requested:
                    self.save_checkpoint()
                    raise Interrupted(f"stopped at step {self.global_step:,}; checkpoint saved: "
                                      f"continue with --resume {self.out}")
                if self.iteration % cfg.checkpoint_every == 0 or self.iteration == cfg.iterations:
                    self.save_checkpoint()
            self.save_policy(self.out / "policy")
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)
            logger.close()
        return row

    def _on_signal(self, signum, frame) -> None:
        if self.stop_requested and not self.saving:  # a second signal: stop now, keep the last checkpoint
            raise KeyboardInterrupt
        self.stop_requested = True

    def _step_env(self, action: np.ndarray):
        action = np.clip(action, self.act_low, self.act_high)
        if self.shield is not None:
            action = self.shield(action)
        obs, reward, term, trunc, info = self.env.step(action)
        reward = reward.astype(np.float64)
        ended = None
        if self.shield is not None:
            vetoed = self.shield.replaced
            reward[vetoed] += self.cfg.shield_penalty
            if self.cfg.shield_ends and vetoed.any():
                ended = vetoed & ~(term | trunc)  # the rest ended by themselves this step
                term = term | ended
                info["shield_ended"] = ended
        done = term | trunc
        final = obs
        if done.any():
            final = obs.copy()
            for i in np.flatnonzero(done):
                if ended is None or not ended[i]:
                    final[i] = info["final_obs"][i]
        if ended is not None and ended.any():  # their next episodes start now
            obs, _ = self.env.reset(options={"reset_mask": ended})
        if not np.isfinite(reward).all():
            raise NonFiniteError("environment reward became non-finite; training stopped")
        return obs, final, reward, term, trunc, done, info

    def _learn_reward(self, reward: np.ndarray, done: np.ndarray) -> np.ndarray:
        r = reward * self.cfg.reward_scale
        return self.reward_norm(r, done) if self.reward_norm is not None else r

    def _episodes(self, stats: dict, reward: np.ndarray, done: np.ndarray, info: dict) -> None:
        self.ep_return += reward
        self.ep_length += 1
        if not done.any():
            return
        idx = np.flatnonzero(done)
        stats["returns"].extend(self.ep_return[idx].tolist())
        stats["lengths"].extend(self.ep_length[idx].tolist())
        ended = info.get("shield_ended")
        by_world = idx if ended is None else idx[~ended[idx]]  # the episodes the world ended
        if ended is not None:
            stats["events"]["shield_end"] += int(ended.sum())
        if by_world.size and "final_info" in info and "event" in info["final_info"]:
            for e in info["final_info"]["event"][by_world]:
                stats["events"][EVENT_NAMES[int(e)]] += 1
        self.ep_return[idx] = 0.0
        self.ep_length[idx] = 0

    def _new_stats(self) -> dict:
        events = {name: 0 for name in EVENT_NAMES[1:]}
        if self.cfg.shield_ends:
            events["shield_end"] = 0
        return {"returns": [], "lengths": [], "events": events, "subgoals": 0, "reached": 0, "unreachable": 0}

    def _collect_flat(self) -> dict:
        cfg, ppo = self.cfg, self.low
        everyone = np.arange(cfg.num_envs)
        stats = self._new_stats()
        asymmetric = cfg.low.critic_threats > 0
        for _ in range(cfg.num_steps):
            extra = self.env.true_threats() if asymmetric else None
            xn, action, logp, value = ppo.act(self.obs, memory=self.memory, extra=extra)
            ppo.buffer.add(everyone, xn, action, logp, value)
            obs, final, reward, _term, trunc, done, info = self._step_env(action)
            r = self._learn_reward(reward, done)
            if cfg.low.bootstrap_truncation and trunc.any():
                final_extra = info["final_true_threats"][trunc] if asymmetric else None
                r[trunc] += cfg.low.gamma * ppo.value(final[trunc], self._hidden(trunc), extra=final_extra)
            ppo.buffer.finish(everyone, r, cfg.low.gamma, done)
            self._forget(done)
            self._episodes(stats, reward, done, info)
            self.obs = obs
            self.global_step += cfg.num_envs
        stats["bootstrap_low"] = ppo.value(self.obs, self._hidden(),
                                           extra=self.env.true_threats() if asymmetric else None)
        return stats

    def _hidden(self, rows: np.ndarray | None = None) -> np.ndarray | None:
        """The recurrent state the next step of these envs (all: None) starts from; None if feed-forward."""
        if self.memory is None:
            return None
        return self.memory.h if rows is None else self.memory.h[rows]

    def _forget(self, done: np.ndarray) -> None:
        """A recurrent learner starts each env's next episode from a zero state."""
        if self.memory is not None and done.any():
            self.memory.reset(done)

    def _choose_subgoals(self, s: SubgoalState, idx: np.ndarray, stats: dict, pretrain: bool) -> None:
        """The high level opens a new interval in ``s`` for envs ``idx`` at their current observation."""
        high, sg = self.high, self.cfg.subgoals
        assert high is not None
        xn, a_h, logp_h, v_h = high.act(self.obs[idx], update_stats=not pretrain)
        if pretrain:
            a_h = self.pretrain_rng.uniform(-1.0, 1.0, size=a_h.shape).astype(np.float32)
        high.buffer.add(idx, xn, a_h, logp_h, v_h)
        s.open[idx] = True
        s.goal[idx] = self.geometry.subgoal(self.obs[idx], a_h)
        s.k[idx] = 0
        s.r_high[idx] = self._unreachable(idx, s.goal[idx]) * sg.unreachable_penalty
        stats["unreachable"] += int((s.r_high[idx] != 0).sum())
        stats["subgoals"] += idx.size

    def _collect_hier(self, s: SubgoalState) -> tuple[dict, SubgoalState]:
        """Algorithm 1: the high level sets sub-goals, the low level flies to them; both buffers fill.
        ``s`` is the snapshot of the carried state the rollout starts from; it is returned as the
        rollout leaves it, for the update.

        A sub-goal interval ends when the sub-goal is reached, after M steps, or when the episode
        ends, never at a rollout boundary: an interval still open when the rollout ends stays open
        (its cell moves to the front of the next rollout's buffer), so sub-goals are set at the same
        moments as the deployed policy sets them."""
        cfg, geo, low, high = self.cfg, self.geometry, self.low, self.high
        assert high is not None
        sg = cfg.subgoals
        n = cfg.num_envs
        everyone = np.arange(n)
        stats = self._new_stats()
        g_high = cfg.high.gamma
        pretrain = self.global_step < cfg.low_pretrain_steps
        stats["pretrain"] = pretrain
        if not s.open.all():
            self._choose_subgoals(s, np.flatnonzero(~s.open), stats, pretrain)
        for _ in range(cfg.num_steps):
            goal, k = s.goal, s.k
            low_obs = geo.low_obs(self.obs, goal, k)
            xn, action, logp, value = low.act(low_obs, memory=self.memory)
            low.buffer.add(everyone, xn, action, logp, value)
            obs, final, reward, term, trunc, done, info = self._step_env(action)
            k += 1
            reached = geo.distance(final, goal) <= sg.reach_radius_m
            terms = np.stack([info["reward_terms"][name] for name in TERM_NAMES], axis=1)
            r_low = self._learn_reward(geo.low_reward(self.obs, final, goal, terms, reached), done)
            interval_end = reached | done | (k >= sg.interval)
            if sg.low_horizon == "interval":
                # Each sub-goal interval is an episode: reaching ends it (terminal), running out of
                # time truncates it (bootstrapped), as does the world's time limit.
                cut_low = interval_end
                boot = interval_end & ~reached & ~term
            else:  # one return over the whole flight, across sub-goals
                cut_low = done
                boot = trunc.copy()
            if not cfg.low.bootstrap_truncation:
                boot[:] = False
            if boot.any():
                r_low[boot] += cfg.low.gamma * low.value(geo.low_obs(final[boot], goal[boot], k[boot]),
                                                         self._hidden(boot))
            low.buffer.finish(everyone, r_low, cfg.low.gamma, cut_low)
            self._forget(done)
            s.r_high[:] += reward * (g_high ** (k - 1))
            self._episodes(stats, reward, done, info)
            self.obs = obs
            self.global_step += n
            if interval_end.any():
                idx = np.flatnonzero(interval_end)
                bonus = np.where(reached[idx], sg.completed_reward, sg.missed_reward) * sg.subgoal_reward_weight
                r_h = (s.r_high[idx] + bonus) * cfg.reward_scale
                disc = g_high ** k[idx]
                tr = trunc[idx] & cfg.high.bootstrap_truncation
                if tr.any():
                    r_h[tr] += disc[tr] * high.value(final[idx[tr]])
                closing = s.open[idx]
                high.buffer.finish(idx[closing], r_h[closing], disc[closing], done[idx[closing]])
                stats["reached"] += int(reached[idx].sum())
                self._choose_subgoals(s, idx, stats, pretrain)
        # Bootstraps: the state after the rollout with the sub-goal it is flying to (low level), and
        # the value of the interval each env has open (high level).
        stats["bootstrap_low"] = low.value(geo.low_obs(self.obs, s.goal, s.k), self._hidden())
        hb = high.buffer
        stats["bootstrap_high"] = hb.values[np.minimum(hb.ptr, hb.capacity - 1), everyone].copy()
        return stats, s

    def _unreachable(self, idx: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """1.0 where a sub-goal lies inside a threat grown by the safety margin (simulator truth)."""
        env = self.env
        d = np.hypot(env.threat_pos[idx, :, 0] - goal[:, None, 0], env.threat_pos[idx, :, 1] - goal[:, None, 1])
        inside = (d < env.threat_radius[idx] + self.world.safety_margin_m) & (env.threat_radius[idx] > 0)
        return inside.any(axis=1).astype(np.float64)

    def _update(self, stats: dict, carried: SubgoalState) -> tuple[dict[str, float], SubgoalState]:
        """Update the learners on the rollout's buffers; ``carried`` is H-PPO's state as the rollout
        left it (its open intervals' cells stay in the high buffer). Returns the metrics and the state
        the next rollout starts from: ``carried``, or after a pretraining rollout (whose high-level
        cells are dropped) the same with every interval closed."""
        row: dict[str, float] = {}
        metrics = self.low.update(stats["bootstrap_low"], self.gen)
        for key in METRIC_KEYS:
            row[f"losses/{key}"] = metrics.get(key, math.nan)
        row["charts/learning_rate"] = metrics.get("learning_rate", math.nan)
        if self.high is not None and stats.get("pretrain"):
            self.high.buffer.clear()  # random sub-goals teach the high level nothing
            carried = carried.closed()
            metrics_h: dict[str, float] = {}
        elif self.high is not None:
            metrics_h = self.high.update(stats["bootstrap_high"], self.gen, keep_open=carried.open)
        if self.high is not None:
            for key in METRIC_KEYS:
                row[f"losses_high/{key}"] = metrics_h.get(key, math.nan)
            row["charts/subgoals"] = stats["subgoals"]
            row["charts/subgoal_reach_rate"] = stats["reached"] / max(stats["subgoals"], 1)
            row["charts/subgoal_unreachable_rate"] = stats["unreachable"] / max(stats["subgoals"], 1)
        episodes = len(stats["returns"])
        row["charts/episodes"] = episodes
        row["charts/episodic_return"] = float(np.mean(stats["returns"])) if episodes else math.nan
        row["charts/episodic_length"] = float(np.mean(stats["lengths"])) if episodes else math.nan
        if self.world is not None:
            row["charts/success_rate"] = stats["events"]["arrival"] / episodes if episodes else math.nan
            for name, count in stats["events"].items():
                row[f"events/{name}"] = count
        return row, carried

    # -- checkpoints ---------------------------------------------------------------------------------
    def _meta(self, kind: str) -> dict[str, Any]:
        meta: dict[str, Any] = {
            "kind": kind, "algo": self.cfg.algo, "config": self.cfg.to_dict(), "iteration": self.iteration,
            "global_step": self.global_step, "commit": git_commit(),
        }
        if self.world is not None:
            arena = self.env.scenario.arena
            meta["world"] = dataclasses.asdict(self.world)
            meta["arena_m"] = [arena.length_m, arena.width_m]
            meta["scenario"] = self.cfg.scenario  # the preset name or file it was trained on
            meta["scenario_name"] = self.env.scenario.name
            if self.cfg.scenario not in PRESETS:  # the map itself, for evaluation where the file is not
                named = self.env.scenario if self.curriculum is None else load_scenario(self.cfg.scenario)
                meta["scenario_map"] = scenario_to_dict(named)
        return meta

    def _model_tensors(self) -> dict[str, torch.Tensor]:
        """The actors, log-stds and observation normalisers (no critics: a policy file only acts)."""
        out = {}
        for prefix, learner in (("low", self.low), ("high", self.high)):
            if learner is not None:
                out.update({f"{prefix}.model.{k}": v.detach().clone() for k, v in learner.model.state_dict().items()
                            if not k.startswith(("critic.", "critic_rms."))})
        return out

    def save_policy(self, base: str | Path) -> None:
        """The trained policy alone (weights and normalisers), for evaluation and deployment."""
        save_pair(base, self._model_tensors(), self._meta("policy"))

    def save_checkpoint(self) -> None:
        tensors = self.low.tensors("low.")
        if self.high is not None:
            tensors.update(self.high.tensors("high."))
        tensors["rng.torch"] = torch.get_rng_state()
        tensors["rng.minibatch"] = self.gen.get_state()
        if self.high is not None:
            hb = self.high.buffer
            for part, name in SubgoalState.TENSOR_NAMES.items():
                tensors[name] = torch.as_tensor(getattr(self.carried, part))
            for name in ("obs", "actions", "logprobs", "values"):  # the open cells, at slot 0
                tensors[f"hier.cell.{name}"] = torch.as_tensor(getattr(hb, name)[0].copy())
        if self.memory is not None:
            for part, name in Memory.TENSOR_NAMES.items():
                tensors[name] = torch.as_tensor(getattr(self.memory, part))
        tensors["episodes.return"] = torch.as_tensor(self.ep_return)
        tensors["episodes.length"] = torch.as_tensor(self.ep_length)
        meta = self._meta("checkpoint")
        meta["pretrain_rng"] = self.pretrain_rng.bit_generator.state
        if hasattr(self.env, "get_state"):
            arrays, rng_states = self.env.get_state()
            for name, value in arrays.items():
                tensors[f"env.{name}"] = torch.as_tensor(value)
            meta["env_rng"] = rng_states
            tensors["env.current_obs"] = torch.as_tensor(self.obs)
        if self.reward_norm is not None:
            rn = self.reward_norm
            tensors["reward_norm.ret"] = torch.as_tensor(rn.ret)
            meta["reward_norm"] = [rn.mean, rn.var, rn.count]
        for name, value in tensors.items():
            if value.is_floating_point() and not torch.isfinite(value).all():
                raise NonFiniteError(f"{name} became non-finite; training stopped, last good checkpoint kept")
        self.saving = True
        try:
            save_pair(self.out / "checkpoint", tensors, meta)
        finally:
            self.saving = False

    def _load_checkpoint(self) -> None:
        cfg = self.cfg
        tensors, meta = load_pair(self.out / "checkpoint")
        if meta.get("kind") != "checkpoint":
            raise UserError(f"{self.out}/checkpoint.json is a {meta.get('kind')!r} file, not a training checkpoint")
        if self.cfg.env_id is not None:
            raise UserError("resume works for the UAV world only (a Gymnasium task's state cannot be saved)")
        # Settings that only shape how the run is executed may differ on resume.
        free = ("torch_threads", "rollout_threads", "checkpoint_every")
        # Settings added since the checkpoint was written take their defaults (what it was made with).
        saved = {k: v for k, v in TrainConfig.from_dict(meta.get("config") or {}).to_dict().items() if k not in free}
        mine = {k: v for k, v in self.cfg.to_dict().items() if k not in free}
        if saved != mine:
            diff = sorted(k for k in set(saved) | set(mine) if saved.get(k) != mine.get(k))
            raise UserError(f"{self.out}: the checkpoint was made with a different configuration "
                            f"(differs in: {', '.join(diff)})")
        levels = (("low", self.low), ("high", self.high))
        expected = {f"{prefix}.model.{k}": tuple(v.shape) for prefix, learner in levels
                    if learner is not None for k, v in learner.model.state_dict().items()}
        world = "" if self.world is None else f"observation {self.world.observation!r}, n_rays {self.world.n_rays}, "
        hidden = f"low.hidden {list(cfg.low.hidden)}" + (f", high.hidden {list(cfg.high.hidden)}" if self.hier else "")
        check_shapes(tensors, expected, f"{self.out}/checkpoint", world + hidden)
        try:
            self.low.load_tensors(tensors, "low.")
            if self.high is not None:
                self.high.load_tensors(tensors, "high.")
            torch.set_rng_state(tensors["rng.torch"])
            self.gen.set_state(tensors["rng.minibatch"])
            self.pretrain_rng.bit_generator.state = meta["pretrain_rng"]
            if self.high is not None:
                for part, name in SubgoalState.TENSOR_NAMES.items():
                    getattr(self.carried, part)[:] = tensors[name].numpy()
                for name in ("obs", "actions", "logprobs", "values"):
                    getattr(self.high.buffer, name)[0] = tensors[f"hier.cell.{name}"].numpy()
            if self.memory is not None:
                for part, name in Memory.TENSOR_NAMES.items():
                    getattr(self.memory, part)[:] = tensors[name].numpy()
            self.ep_return[:] = tensors["episodes.return"].numpy()
            self.ep_length[:] = tensors["episodes.length"].numpy()
            if hasattr(self.env, "set_state"):
                arrays = {k[4:]: v.numpy() for k, v in tensors.items()
                          if k.startswith("env.") and k != "env.current_obs"}
                self.env.set_state(arrays, meta["env_rng"])
                self.obs = tensors["env.current_obs"].numpy().copy()
            if self.reward_norm is not None:
                self.reward_norm.ret[:] = tensors["reward_norm.ret"].numpy()
                self.reward_norm.mean, self.reward_norm.var, self.reward_norm.count = meta["reward_norm"]
        except (KeyError, RuntimeError, ValueError) as exc:
            raise UserError(f"{self.out}/checkpoint.safetensors does not fit this run: {exc}".splitlines()[0]) from None
        self.iteration = int(meta["iteration"])
        self.global_step = int(meta["global_step"])


def _iteration(row: dict[str, Any]) -> float:
    """The iteration of a metrics.csv row; a row cut short by a kill counts as after every checkpoint."""
    try:
        return int(float(row["iteration"]))
    except (KeyError, TypeError, ValueError):
        return math.inf


class MetricLogger:
    """CSV plus TensorBoard, one row per iteration, under CleanRL's names. On resume the CSV is cut
    back to the checkpoint's iteration and TensorBoard purges the later steps."""

    def __init__(self, out: Path, purge_step: int | None = None, keep_iterations: int = 0) -> None:
        self.path = out / "metrics.csv"
        self.rows: list[dict[str, Any]] = []
        if keep_iterations and self.path.exists():
            with open(self.path, newline="") as f:
                self.rows = [r for r in csv.DictReader(f) if _iteration(r) <= keep_iterations]
        else:  # a fresh run: no curves of an earlier run in this folder
            if self.path.exists():
                self.path.unlink()
            import shutil

            shutil.rmtree(out / "tb", ignore_errors=True)
        self.fields: list[str] | None = list(self.rows[0]) if self.rows else None
        if self.rows:
            self._rewrite()
        self.tb = None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(out / "tb"), purge_step=purge_step)
        except ImportError:  # tensorboard is optional; the CSV carries the same numbers
            self.tb = None

    def _rewrite(self) -> None:
        with atomic_path(self.path) as tmp, open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.fields)
            w.writeheader()
            w.writerows(self.rows)

    def write(self, row: dict[str, float], step: int) -> None:
        if self.fields is None:
            self.fields = list(row)
            self._rewrite()
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore").writerow(row)
        if self.tb is not None:
            for key, value in row.items():
                if key not in ("iteration", "global_step") and isinstance(value, (int, float)) and math.isfinite(value):
                    self.tb.add_scalar(key, value, step)

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()
