"""A trained policy as a controller: loaded from a policy or checkpoint file, run in numpy.

The deterministic action is the Gaussian's mean. Inference is a plain numpy forward pass (no torch
dispatch), which keeps one decision for one UAV in the tens of microseconds; ``test_learners``
checks it against the torch network it was trained as.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hppo_uav.errors import UserError
from hppo_uav.learners import ALGO_NAMES
from hppo_uav.learners.checkpoint import check_shapes, load_pair, resolve_policy_path
from hppo_uav.learners.subgoals import SUBGOAL_FEATURES, SubgoalConfig, SubgoalGeometry
from hppo_uav.world.config import WorldConfig


class NumpyActor:
    """Observation normaliser plus actor MLP of one level (and a recurrent level's GRU cell), as
    float32 numpy arrays. A recurrent actor is stateless here too: :meth:`step` takes the hidden
    state and returns the next; :class:`TrainedPolicy` keeps it per row."""

    def __init__(self, tensors: dict[str, torch.Tensor], prefix: str, activation: str, norm_obs: bool) -> None:
        def get(name: str) -> np.ndarray:
            key = f"{prefix}model.{name}"
            if key not in tensors:
                raise UserError(f"policy file lacks tensor {key!r}: not a policy of this kind")
            return tensors[key].float().numpy()

        self.mean = get("obs_rms.mean")
        self.std = np.sqrt(get("obs_rms.var") + np.float32(1e-8))
        self.norm_obs = norm_obs
        self.layers: list[tuple[np.ndarray, np.ndarray]] = []
        j = 0
        while f"{prefix}model.actor.{j}.weight" in tensors:
            self.layers.append((np.ascontiguousarray(get(f"actor.{j}.weight").T), get(f"actor.{j}.bias")))
            j += 2
        if not self.layers:
            raise UserError(f"policy file holds no actor under {prefix!r}")
        self.relu = activation == "relu"
        log_std = f"{prefix}model.log_std"  # Gaussian actors; a deterministic one's last layer is the action
        self.act_dim = int(tensors[log_std].shape[0] if log_std in tensors else self.layers[-1][1].shape[0])
        self.obs_dim = int(self.mean.shape[0])
        self.memory_size = 0
        """Width of the GRU's hidden state (0: feed-forward)."""
        if f"{prefix}model.rnn.weight_ih" in tensors:
            # torch's GRUCell, gates stacked r, z, n: x @ w_ih + b_ih and h @ w_hh + b_hh, transposed once
            self.w_ih, self.b_ih = np.ascontiguousarray(get("rnn.weight_ih").T), get("rnn.bias_ih")
            self.w_hh, self.b_hh = np.ascontiguousarray(get("rnn.weight_hh").T), get("rnn.bias_hh")
            self.memory_size = int(self.b_hh.shape[0]) // 3

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, np.float32)
        if not self.norm_obs:
            return x
        # The clip to [-10, 10] as two in-place ufuncs: the same values as np.clip, without its
        # wrapper's overhead, which for one UAV is a tenth of a decision.
        x = (x - self.mean) / self.std
        np.maximum(x, -10.0, out=x)
        return np.minimum(x, 10.0, out=x)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.memory_size:
            raise TypeError("a recurrent actor needs its hidden state: call step(obs, h)")
        return self._mlp(self.normalize(obs))

    def step(self, obs: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A recurrent actor's output for a batch of raw observations from hidden states h (rows, H),
        and the next hidden states: h' = GRU(x, h), the MLP on [x, h']."""
        x = self.normalize(obs)
        gi = x @ self.w_ih + self.b_ih
        gh = h @ self.w_hh + self.b_hh
        m = self.memory_size
        rz = 1.0 / (1.0 + np.exp(-(gi[:, :2 * m] + gh[:, :2 * m])))
        r, z = rz[:, :m], rz[:, m:]
        n = np.tanh(gi[:, 2 * m:] + r * gh[:, 2 * m:])
        h_new = (n + z * (h - n)).astype(np.float32)
        return self._mlp(np.concatenate((x, h_new), axis=1)), h_new

    def _mlp(self, x: np.ndarray) -> np.ndarray:
        last = len(self.layers) - 1
        for j, (w, b) in enumerate(self.layers):
            x = x @ w
            x += b  # in place: the values of x @ w + b, one array fewer per layer
            if j < last:
                if self.relu:
                    np.maximum(x, 0.0, out=x)
                else:
                    np.tanh(x, out=x)
        return x[:, :self.act_dim]


def _check_level(tensors: dict[str, torch.Tensor], prefix: str, inputs: int, hidden: list[int] | None,
                 where: str, settings: str, level: str, memory: int = 0) -> None:
    """One level's tensors against the shapes the JSON implies: the observation size (from the
    world's observation and rays; H-PPO's low level adds the sub-goal features), the hidden widths,
    a recurrent level's GRU (``memory``: its state's width, which the actor also reads), and a last
    layer that ends in the 2 actions (or their means and log-stds)."""
    settings = f"{settings}: {inputs} inputs to the {level} level"
    expected = {f"{prefix}model.obs_rms.mean": (inputs,), f"{prefix}model.obs_rms.var": (inputs,)}
    if memory:
        settings += f"; {level}.recurrent gru, {level}.recurrent_size {memory}"
        expected.update({f"{prefix}model.rnn.weight_ih": (3 * memory, inputs),
                         f"{prefix}model.rnn.weight_hh": (3 * memory, memory),
                         f"{prefix}model.rnn.bias_ih": (3 * memory,), f"{prefix}model.rnn.bias_hh": (3 * memory,)})
    elif f"{prefix}model.rnn.weight_ih" in tensors:
        raise UserError(f"{where}: the .safetensors file holds a recurrent {level} level that the JSON's settings "
                        f"({settings}) do not describe: the two halves of the pair do not match")
    inputs += memory
    if hidden is not None:
        settings += f"; {level}.hidden {list(hidden)}"
        widths = [inputs, *(int(h) for h in hidden)]
        for j in range(len(hidden)):
            expected[f"{prefix}model.actor.{2 * j}.weight"] = (widths[j + 1], widths[j])
    check_shapes(tensors, expected, where, settings)
    last = 0
    while f"{prefix}model.actor.{last + 2}.weight" in tensors:
        last += 2
    key = f"{prefix}model.actor.{last}.weight"
    if key in tensors:
        first_in = tensors[f"{prefix}model.actor.0.weight"].shape[-1]
        out = tensors[key].shape[0]
        if first_in != inputs or out not in (2, 4) or (hidden is not None and last != 2 * len(hidden)):
            raise UserError(f"{where}: the JSON's settings ({settings}) do not fit the actor in the .safetensors "
                            f"file ({last // 2 + 1} layers, {first_in} inputs, {out} outputs): the two halves of "
                            "the pair do not match")


class TrainedPolicy:
    """Controller (obs batch -> actions in [-1, 1]) of a flat PPO or an H-PPO run.

    H-PPO keeps each row's sub-goal and interval step between calls; ``reset()`` (called by
    :func:`hppo_uav.rollout.fly` at each episode start) clears them.
    """

    def __init__(self, tensors: dict[str, torch.Tensor], meta: dict[str, Any], source: str = "policy") -> None:
        try:
            cfg = meta["config"]
            self.algo = meta["algo"]
            world = WorldConfig.from_dict(meta["world"])
            arena = meta["arena_m"]
            # SB3 baselines (hppo_uav.learners.baselines) describe their exported actor in meta["actor"].
            low = meta.get("actor") or cfg["low"]
            high, subgoals = cfg.get("high"), cfg.get("subgoals")
            self.meta = meta
            self.world = world
            self.scenario = meta.get("scenario")
            self.low = NumpyActor(tensors, "low.", low["activation"], low["norm_obs"])
            self.tanh = low.get("squash") == "tanh"
            self.hier = self.algo == "hppo"
            self.goal: np.ndarray | None = None
            self.k: np.ndarray | None = None
            self.h: np.ndarray | None = None
            """A recurrent policy's hidden state per row, zero at each episode's start (``reset``)."""
            obs_size = world.observation_size()
            settings = f"observation {world.observation!r}, n_rays {world.n_rays}"
            memory = int(low.get("recurrent_size", 0)) if low.get("recurrent", "none") == "gru" else 0
            _check_level(tensors, "low.", obs_size + (SUBGOAL_FEATURES if self.hier else 0),
                         None if "actor" in meta else low.get("hidden"), source, settings, "low", memory)
            if self.hier:
                _check_level(tensors, "high.", obs_size, high.get("hidden"), source, settings, "high")
                self.high = NumpyActor(tensors, "high.", high["activation"], high["norm_obs"])
                sg = SubgoalConfig(**subgoals)
                self.subgoals = sg
                self.geometry = SubgoalGeometry(world, (arena[0], arena[1]), sg)
                self._buf = np.zeros((1, self.low.obs_dim), np.float32)
                self._heading = world.observation_layout()["heading"].start
                self._sincos = world.angles == "sincos"
        except (KeyError, TypeError, AttributeError) as exc:
            raise UserError(f"{source}: metadata does not describe a policy of this hppo-uav version "
                            f"({exc.__class__.__name__}: {exc})") from None

    @classmethod
    def load(cls, source: str | Path) -> TrainedPolicy:
        base = resolve_policy_path(source)
        tensors, meta = load_pair(base)
        return cls(tensors, meta, str(base))

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Every row (or the rows of a batch where ``rows`` is true or listed) starts a new episode:
        H-PPO chooses a new sub-goal at its next call, a recurrent policy starts from a zero state."""
        if rows is None:
            self.goal = None
            self.k = None
            self.h = None
            return
        if self.k is not None:
            self.k[rows] = self.subgoals.interval
        if self.h is not None:
            self.h[rows] = 0.0

    @property
    def recurrent(self) -> bool:
        return self.low.memory_size > 0

    def _low(self, x: np.ndarray) -> np.ndarray:
        """The low level's (flat policy's) output; a recurrent one advances each row's hidden state,
        starting from zero where the batch size changed or after ``reset``."""
        if not self.low.memory_size:
            return self.low(x)
        if self.h is None or self.h.shape[0] != len(x):
            self.h = np.zeros((len(x), self.low.memory_size), np.float32)
        out, self.h = self.low.step(x, self.h)
        return out

    def expected_observation_size(self) -> int:
        return self.world.observation_size()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, np.float64)
        if obs.ndim < 2:
            obs = np.atleast_2d(obs)
        if not self.hier:
            action = self._low(obs)
            if self.tanh:  # a fresh array: clipped in place, to np.clip's values
                action = np.tanh(action)
                np.maximum(action, -1.0, out=action)
                return np.minimum(action, 1.0, out=action)
            return np.minimum(np.maximum(action, -1.0), 1.0)
        geo, sg = self.geometry, self.subgoals
        n = len(obs)
        if n == 1 and self.goal is not None and self.goal.shape[0] == 1:
            return self._one(obs)
        if self.goal is None or self.goal.shape[0] != n:
            self.goal = np.zeros((n, 2))
            self.k = np.full(n, sg.interval, np.int64)
        assert self.k is not None
        need = (self.k >= sg.interval) | (geo.distance(obs, self.goal) <= sg.reach_radius_m)
        if need.any():
            idx = np.flatnonzero(need)
            self.goal[idx] = geo.subgoal(obs[idx], self.high(obs[idx]))
            self.k[idx] = 0
        action = self._low(geo.low_obs(obs, self.goal, self.k).astype(np.float64))
        self.k += 1
        return np.clip(action, -1.0, 1.0)

    def _one(self, obs: np.ndarray) -> np.ndarray:
        """One UAV: the same sub-goal logic as the batch path with scalar math (about 3x faster;
        ``test_learners`` checks the two agree)."""
        geo, sg = self.geometry, self.subgoals
        assert self.goal is not None and self.k is not None
        row = obs[0]
        x, y = row[0] * geo.length_m, row[1] * geo.width_m
        gx, gy = self.goal[0]
        if self.k[0] >= sg.interval or math.hypot(gx - x, gy - y) <= sg.reach_radius_m:
            self.goal[0] = geo.subgoal(obs, self.high(obs))[0]
            self.k[0] = 0
            gx, gy = self.goal[0]
        h = self._heading
        if self._sincos:
            b = math.atan2(row[h + 1], row[h])
        else:
            b = row[h] * math.pi
        c, s = math.cos(b), math.sin(b)
        dx, dy = gx - x, gy - y
        r = sg.max_range_m
        buf = self._buf
        buf[0, :-4] = row
        buf[0, -4] = (c * dx + s * dy) / r
        buf[0, -3] = (-s * dx + c * dy) / r
        buf[0, -2] = math.hypot(dx, dy) / r
        buf[0, -1] = 1.0 - self.k[0] / sg.interval
        self.k[0] += 1
        return np.clip(self._low(buf), -1.0, 1.0)

    def current_subgoal(self) -> tuple[np.ndarray, int, int] | None:
        """H-PPO: the sub-goal (x, y) in metres that row 0's last action flew to, the steps into
        its interval at that action (0: chosen then) and the interval M; None for a flat policy."""
        if not self.hier or self.goal is None or self.k is None:
            return None
        return self.goal[0].copy(), int(self.k[0]) - 1, self.subgoals.interval

    def describe(self) -> str:
        steps = self.meta.get("global_step")
        commit = self.meta.get("commit")
        made = f", made at commit {commit}" if isinstance(commit, str) and commit else ""
        w = self.world
        sees = f" with {w.n_rays} rays{' and border rays' if w.border_rays else ''}"
        name = f"{ALGO_NAMES.get(self.algo, self.algo)} policy{sees}"
        return (f"{name}, {steps:,} training steps on {self.scenario}, seed {self.meta['config']['seed']}"
                f"{made}" if isinstance(steps, int) else f"{name}{made}")
