"""The paper's baselines from Stable-Baselines3: SAC, DDPG, and SB3's PPO as a cross-check of ours.

They train on the same batched world through its SB3 ``VecEnv`` adapter (:mod:`hppo_uav.envs.sb3`),
with the same observation and reward (scaled by ``reward_scale`` as our PPO's) and SB3's
``VecNormalize`` for the observation. The run folder has the layout of our own runs: ``config.json``,
``metrics.csv`` and ``tb/`` under the same metric names, and ``policy.{safetensors,json}``: the
actor and the observation statistics exported to the project's pickle-free format, so
``hppo-uav evaluate`` and :class:`~hppo_uav.learners.policy.TrainedPolicy` fly it like any other.
SB3's own ``.zip`` (which unpickles on load) is never written or read.

Off-policy cost on this machine: SB3 SAC with one env and one gradient step per env step manages
about 50 env steps/s, so the paper's 720k steps would take four hours. The defaults here collect
from ``num_envs`` = 16 envs and take ``gradient_steps`` = 1 update of 256 samples per vector step
(one update per 16 env steps): about 45k updates for paper-15, within 20 minutes here. SB3 runs
do not resume: a killed run starts again (its folder is rewritten).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hppo_uav.errors import UserError
from hppo_uav.learners import SB3_ALGOS
from hppo_uav.learners.checkpoint import save_pair
from hppo_uav.learners.ppo import NonFiniteError
from hppo_uav.learners.train import MetricLogger, git_commit
from hppo_uav.settings import coerce as _coerce
from hppo_uav.threads import limit_threads
from hppo_uav.world.config import world_overrides
from hppo_uav.world.physics import EVENT_NAMES
from hppo_uav.world.scenario import PRESETS, scenario_to_dict


@dataclass
class SB3Config:
    """Settings of one SB3 run (saved as ``config.json``). Defaults differ per algorithm: see
    :meth:`for_algo`."""

    algo: str = "sac"
    """sac, ddpg or sb3-ppo."""
    scenario: str = "paper-5"
    world: dict[str, Any] = field(default_factory=dict)
    """WorldConfig overrides, as for our learners (e.g. {"variant": "rich"})."""
    total_steps: int = 300_000
    seed: int = 0
    num_envs: int = 16
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layers of actor and critic (SB3's default for SAC and DDPG; sb3-ppo: our PPO's 3 x 256)."""
    learning_rate: float = 3e-4
    gamma: float = 0.99
    reward_scale: float = 0.1
    """Rewards are multiplied by this before learning (as for our PPO)."""
    norm_obs: bool = True
    """SB3 ``VecNormalize`` on the observation (running mean and variance, clipped at 10)."""
    norm_reward: bool = False
    """SB3 ``VecNormalize`` on the reward: divided by the running deviation of the discounted return."""
    # Off-policy (SAC, DDPG).
    batch_size: int = 256
    buffer_size: int = 1_000_000
    learning_starts: int = 10_000
    """Env steps of uniformly random actions before the first update."""
    train_freq: int = 1
    """Vector steps between updates (each vector step is num_envs env steps)."""
    gradient_steps: int = 1
    """Gradient steps per update: gradient_steps / (train_freq * num_envs) updates per env step."""
    tau: float = 0.005
    action_noise_std: float = 0.1
    """DDPG: Gaussian exploration noise on the action (in units of the action range)."""
    # On-policy (sb3-ppo): our PPO's settings.
    n_steps: int = 128
    n_epochs: int = 4
    num_minibatches: int = 4
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    anneal_lr: bool = True
    log_std_init: float = 0.0
    """sb3-ppo: initial log standard deviation of the Gaussian policy (SB3's ``log_std_init``)."""
    torch_threads: int = 0
    log_every_steps: int = 10_000
    """Write a metrics row every this many env steps."""

    @classmethod
    def for_algo(cls, algo: str) -> SB3Config:
        if algo == "sb3-ppo":  # 10 epochs: the tuning sweep's choice, as for our PPO (docs/tuning.md); 4 before
            return cls(algo=algo, num_envs=32, hidden=(256, 256, 256), gamma=0.995, n_epochs=10)
        return cls(algo=algo)

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "config") -> SB3Config:
        if not isinstance(data, dict):
            raise UserError(f"{where}: expected a mapping, got {type(data).__name__}")
        algo = data.get("algo", "sac")
        if algo not in SB3_ALGOS:
            raise UserError(f"{where}.algo: must be one of {', '.join(SB3_ALGOS)}, got {algo!r}")
        base = cls.for_algo(algo)
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - fields)
        if unknown:
            raise UserError(f"{where}: unknown setting {unknown[0]!r} for {algo} (known: {', '.join(sorted(fields))})")
        values = {name: _coerce(value, getattr(base, name), f"{where}.{name}") for name, value in data.items()}
        if "world" in values:
            values["world"] = world_overrides(values["world"], f"{where}.world")
        return dataclasses.replace(base, **values)

    def check(self) -> None:
        if self.seed < 0:
            raise UserError(f"seed must be >= 0, got {self.seed}")
        if self.seed >= 2**32:
            raise UserError(f"seed must be < 2**32, got {self.seed}")
        for name in ("total_steps", "num_envs", "batch_size", "buffer_size", "train_freq", "gradient_steps",
                     "n_steps", "n_epochs", "num_minibatches", "log_every_steps"):
            if int(getattr(self, name)) < 1:
                raise UserError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("learning_rate", "reward_scale"):
            if not getattr(self, name) > 0:
                raise UserError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.gamma <= 1:
            raise UserError(f"gamma must lie in (0, 1], got {self.gamma}")
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise UserError(f"hidden must be a list of layer sizes >= 1, got {list(self.hidden)}")
        if self.algo == "sb3-ppo" and (self.n_steps * self.num_envs) % self.num_minibatches:
            raise UserError(f"n_steps * num_envs ({self.n_steps * self.num_envs}) must divide into "
                            f"num_minibatches ({self.num_minibatches})")
        if self.action_noise_std < 0:
            raise UserError(f"action_noise_std must be >= 0, got {self.action_noise_std}")

    @property
    def updates_per_env_step(self) -> float:
        return self.gradient_steps / (self.train_freq * self.num_envs)

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self)))


def make_env(cfg: SB3Config):
    """The run's SB3 environment: the batched world, its adapter, and VecNormalize."""
    from gymnasium.vector import AutoresetMode
    from stable_baselines3.common.vec_env import VecNormalize

    from hppo_uav.envs.sb3 import SB3VecEnv
    from hppo_uav.envs.vector import ManeuverVectorEnv

    venv = ManeuverVectorEnv(cfg.num_envs, cfg.scenario, autoreset_mode=AutoresetMode.SAME_STEP, **cfg.world)
    env = SB3VecEnv(venv, reward_scale=cfg.reward_scale)
    # Layout streams as for our trainer: one 32-bit seed per env, spawned from the run seed.
    env.seed([int(s) for s in np.random.SeedSequence(cfg.seed).generate_state(cfg.num_envs)])
    return VecNormalize(env, norm_obs=cfg.norm_obs, norm_reward=cfg.norm_reward, clip_obs=10.0, gamma=cfg.gamma), venv


def make_model(cfg: SB3Config, env):
    from stable_baselines3 import DDPG, PPO, SAC
    from stable_baselines3.common.noise import NormalActionNoise

    net = [int(h) for h in cfg.hidden]
    common = {"learning_rate": cfg.learning_rate, "gamma": cfg.gamma, "seed": cfg.seed, "device": "cpu",
              "verbose": 0}
    if cfg.algo == "sb3-ppo":
        lr = cfg.learning_rate
        schedule = (lambda progress: progress * lr) if cfg.anneal_lr else lr
        return PPO("MlpPolicy", env, n_steps=cfg.n_steps, batch_size=cfg.n_steps * cfg.num_envs // cfg.num_minibatches,
                   n_epochs=cfg.n_epochs, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range,
                   ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm,
                   policy_kwargs={"net_arch": {"pi": net, "vf": net}, "activation_fn": torch.nn.ReLU,
                                  "log_std_init": cfg.log_std_init},
                   **{**common, "learning_rate": schedule})
    off = {"batch_size": cfg.batch_size, "buffer_size": cfg.buffer_size, "learning_starts": cfg.learning_starts,
           "train_freq": (cfg.train_freq, "step"), "gradient_steps": cfg.gradient_steps, "tau": cfg.tau,
           "policy_kwargs": {"net_arch": net, "activation_fn": torch.nn.ReLU}}
    if cfg.algo == "sac":
        return SAC("MlpPolicy", env, **off, **common)
    noise = NormalActionNoise(np.zeros(2), np.full(2, cfg.action_noise_std))
    return DDPG("MlpPolicy", env, action_noise=noise, **off, **common)


def actor_layers(model) -> tuple[list[torch.nn.Linear], str]:
    """The deterministic actor of an SB3 model as its Linear layers (ReLU between) and the output
    squash: SAC's tanh(mean), DDPG's tanh actor, PPO's Gaussian mean (clipped to the action box)."""
    from stable_baselines3 import DDPG, SAC

    def linears(*modules) -> list[torch.nn.Linear]:
        return [m for mod in modules for m in mod.modules() if isinstance(m, torch.nn.Linear)]

    if isinstance(model, SAC):
        return linears(model.actor.latent_pi, model.actor.mu), "tanh"
    if isinstance(model, DDPG):
        return linears(model.actor.mu), "tanh"
    return linears(model.policy.mlp_extractor.policy_net, model.policy.action_net), "clip"


def export_policy(base: Path, cfg: SB3Config, model, env, venv, global_step: int) -> None:
    """Write the actor and the observation statistics as a policy pair TrainedPolicy can fly."""
    layers, squash = actor_layers(model)
    tensors: dict[str, torch.Tensor] = {}
    for j, lin in enumerate(layers):
        tensors[f"low.model.actor.{2 * j}.weight"] = lin.weight.detach().clone().float()
        tensors[f"low.model.actor.{2 * j}.bias"] = lin.bias.detach().clone().float()
    obs_dim = venv.single_observation_space.shape[0]
    if cfg.norm_obs:
        mean, var = env.obs_rms.mean, env.obs_rms.var
    else:  # identity normalisation
        mean, var = np.zeros(obs_dim), np.full(obs_dim, 1.0 - 1e-8)
    tensors["low.model.obs_rms.mean"] = torch.as_tensor(np.asarray(mean), dtype=torch.float32)
    tensors["low.model.obs_rms.var"] = torch.as_tensor(np.asarray(var), dtype=torch.float32)
    arena = venv.scenario.arena
    meta = {"kind": "policy", "algo": cfg.algo, "config": cfg.to_dict(), "global_step": int(global_step),
            "commit": git_commit(), "world": dataclasses.asdict(venv.config),
            "arena_m": [arena.length_m, arena.width_m], "scenario": cfg.scenario, "scenario_name": venv.scenario.name,
            "actor": {"activation": "relu", "norm_obs": True, "squash": squash}}
    if cfg.scenario not in PRESETS:  # the map itself, for evaluation where the file is not
        meta["scenario_map"] = scenario_to_dict(venv.scenario)
    save_pair(base, tensors, meta)


def train_sb3(cfg: SB3Config, out: str | Path,
              progress: Callable[[int, dict[str, float]], None] | None = None) -> dict[str, float]:
    """Train one SB3 run into ``out``; returns the last metrics row."""
    from stable_baselines3.common.callbacks import BaseCallback

    cfg.check()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.torch_threads > 0:
        limit_threads(cfg.torch_threads)
    (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=1) + "\n")
    for stale in ("policy.json", "policy.safetensors"):
        (out / stale).unlink(missing_ok=True)
    env, venv = make_env(cfg)
    model = make_model(cfg, env)
    logger = MetricLogger(out)
    last: dict[str, float] = {}

    class _Metrics(BaseCallback):
        """A metrics row every ``log_every_steps`` env steps, under our learners' names."""

        def __init__(self) -> None:
            super().__init__()
            self.next_row = cfg.log_every_steps
            self.t0 = time.perf_counter()
            self.step0 = 0
            self.returns: deque[float] = deque(maxlen=100)
            self.wins: deque[float] = deque(maxlen=100)
            self.events: dict[str, int] = dict.fromkeys(EVENT_NAMES[1:], 0)
            self.row = 0

        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"], strict=True):
                if done:
                    self.returns.append(info["episode"]["r"])
                    self.wins.append(float(info["is_success"]))
                    self.events[info["event"]] = self.events.get(info["event"], 0) + 1
            if self.num_timesteps >= self.next_row or self.num_timesteps >= cfg.total_steps:
                self._write()
                self.next_row += cfg.log_every_steps
            return True

        def _write(self) -> None:
            now = time.perf_counter()
            self.row += 1
            row = {"iteration": self.row, "global_step": self.num_timesteps,
                   "charts/episodic_return": float(np.mean(self.returns)) if self.returns else float("nan"),
                   "charts/success_rate": float(np.mean(self.wins)) if self.wins else float("nan"),
                   "charts/SPS": (self.num_timesteps - self.step0) / max(now - self.t0, 1e-9)}
            values = self.model.logger.name_to_value
            for key in ("train/actor_loss", "train/critic_loss", "train/ent_coef", "train/value_loss",
                        "train/policy_gradient_loss", "train/approx_kl", "train/entropy_loss"):
                if key in values:
                    row["losses/" + key.split("/", 1)[1]] = float(values[key])
            for name, count in sorted(self.events.items()):
                row[f"events/{name}"] = count
            self.t0, self.step0 = now, self.num_timesteps
            logger.write(row, self.num_timesteps)
            last.clear()
            last.update(row)
            if progress is not None:
                progress(self.num_timesteps, row)

    try:
        model.learn(total_timesteps=cfg.total_steps, callback=_Metrics())
        for name, value in model.policy.state_dict().items():
            if not torch.isfinite(value).all():
                raise NonFiniteError(f"{cfg.algo}: non-finite weights in {name}")
        export_policy(out / "policy", cfg, model, env, venv, model.num_timesteps)
    finally:
        logger.close()
        env.close()
    return last
