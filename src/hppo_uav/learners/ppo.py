"""The one PPO core under both learners: a Gaussian actor-critic, a rollout buffer and the update.

Clipped surrogate objective (Schulman et al. 2017) with GAE (Schulman et al. 2016), in the form of
CleanRL's ``ppo_continuous_action.py``. The implementation details that change results (Huang et
al., "The 37 implementation details of PPO", 2022) are explicit fields of :class:`PPOConfig`.

The buffer is a grid of (slot, env) cells with a validity mask and a discount per cell, so the same
code serves flat PPO (every env writes one cell per step, discount gamma) and the high level of
H-PPO (an env writes a cell per sub-goal interval, discount gamma^k for an interval of k steps:
the semi-MDP reading of Algorithm 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import torch
from torch import nn

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh}
RECURRENT = ("none", "gru")
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


@dataclass
class PPOConfig:
    """Settings of one PPO learner (one level of H-PPO, or flat PPO)."""

    hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden layer widths of the actor and of the critic (separate networks). Paper: 3 x 256 low level."""
    activation: str = "relu"
    """Hidden activation: relu (paper) or tanh."""
    learning_rate: float = 3e-4
    """Adam step size at the start of training."""
    anneal_lr: bool = True
    """Decay the learning rate linearly to zero over the run."""
    gamma: float = 0.995
    """Discount per environment step (paper Table 2)."""
    gae_lambda: float = 0.95
    """GAE lambda (paper Table 2)."""
    clip_coef: float = 0.2
    """Surrogate clipping epsilon (paper Table 2)."""
    clip_vloss: bool = False
    """Clip the value update around the old value estimate by clip_coef (CleanRL's default; off here,
    as in SB3: with unnormalised returns of 25-40 the clipped critic barely moves, docs/tuning.md)."""
    update_epochs: int = 10
    """Passes over the rollout per update (10: the tuning sweep's choice, docs/tuning.md; was 4)."""
    num_minibatches: int = 4
    """Minibatches per pass (4 x 1024 samples at the default rollout of 32 envs x 128 steps)."""
    norm_adv: bool = True
    """Normalise advantages to zero mean and unit deviation in each minibatch."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    vf_coef: float = 1.0
    """Value loss coefficient: the loss is ``vf_coef * 0.5 * mean((V - R)^2)`` (CleanRL's form), so 1.0
    gives the critic SB3 PPO's weight (SB3's ``vf_coef`` 0.5 times its MSE without the 0.5); it also
    sets the critic's share of the one clipped gradient norm. 1.0 on validation scenarios, docs/tuning.md
    ("Our PPO set as SB3's"); was 0.5."""
    max_grad_norm: float = 0.5
    """Clip the global gradient norm to this value (<= 0: no clipping)."""
    target_kl: float | None = None
    """Stop the epochs early once the approximate KL exceeds this (None: never)."""
    norm_obs: bool = True
    """Normalise observations by a running mean and variance (clipped to +-10), kept with the weights."""
    ortho_init: bool = True
    """Orthogonal initialisation: gain sqrt(2) hidden, 0.01 policy output, 1 value output."""
    state_independent_log_std: bool = True
    """The log standard deviation is a learned vector, not an output of the actor network."""
    init_log_std: float = 0.0
    """Initial log standard deviation of the Gaussian policy (0: std 1 on a [-1, 1] action, SB3's; with
    ``vf_coef`` 1.0 the second round's choice, docs/tuning.md; -1 from the first round, before it 0)."""
    bootstrap_truncation: bool = True
    """On a time-limit truncation add gamma * V(final observation) to the last reward instead of
    treating the end as terminal (Pardo et al. 2018)."""
    recurrent: str = "none"
    """none (feed-forward, the paper) or gru: a GRU cell on the normalised observation whose hidden
    state, concatenated with the observation, feeds the actor and the critic (docs/recurrent.md)."""
    recurrent_size: int = 128
    """Width of the GRU's hidden state (recurrent: gru)."""
    bptt_steps: int = 32
    """Truncated back-propagation through time: the update cuts each env's rollout into chunks of this
    many steps, each started from the hidden state the rollout had there (recurrent: gru)."""
    critic_threats: int = 0
    """An asymmetric critic (flat PPO): k > 0 feeds the critic, beside the observation, the true list
    of the k nearest threats (``envs.vector.true_threats``) with its own running normaliser; the
    actor, and so the policy file, never sees it (docs/teacher.md). 0: the critic sees what the actor
    sees (the paper)."""

    def check(self, where: str = "ppo") -> None:
        from hppo_uav.errors import UserError

        def fail(why: str):
            raise UserError(f"{where}.{why}")

        if self.activation not in ACTIVATIONS:
            fail(f"activation must be one of {', '.join(ACTIVATIONS)}, got {self.activation!r}")
        if not self.hidden or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in self.hidden):
            fail(f"hidden must be a list of positive widths, got {list(self.hidden)}")
        for name in ("learning_rate", "clip_coef"):
            if not getattr(self, name) > 0:
                fail(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("gamma", "gae_lambda"):
            if not 0 <= getattr(self, name) <= 1:
                fail(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        for name in ("ent_coef", "vf_coef", "max_grad_norm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                fail(f"{name} must be a finite number >= 0, got {value!r}")
        if self.target_kl is not None and not (isinstance(self.target_kl, (int, float)) and self.target_kl > 0):
            fail(f"target_kl must be a number > 0 or null, got {self.target_kl!r}")
        for name in ("update_epochs", "num_minibatches"):
            if getattr(self, name) < 1:
                fail(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.recurrent not in RECURRENT:
            fail(f"recurrent must be one of {', '.join(RECURRENT)}, got {self.recurrent!r}")
        for name in ("recurrent_size", "bptt_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                fail(f"{name} must be an integer >= 1, got {value!r}")
        k = self.critic_threats
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            fail(f"critic_threats must be an integer >= 0, got {k!r}")
        if k and self.recurrent != "none":
            fail("critic_threats: the asymmetric critic is for a feed-forward learner (recurrent none)")

    @property
    def memory_size(self) -> int:
        """Width of the hidden state carried from step to step (0: feed-forward)."""
        return self.recurrent_size if self.recurrent == "gru" else 0


class RunningMeanStd(nn.Module):
    """Running mean and variance of observations (parallel-variance update, as in Gymnasium's
    NormalizeObservation). Buffers, so they travel with the weights in a checkpoint."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.to(torch.float64)
        n = x.shape[0]
        if n == 0:
            return
        b_mean = x.mean(0).numpy()
        b_var = x.var(0, unbiased=False).numpy()
        # The rest is elementwise float64 arithmetic on a few numbers: numpy rounds it as torch
        # does and costs a fraction of torch's per-call overhead (this runs at every rollout step).
        mean, var, count = self.mean.numpy(), self.var.numpy(), float(self.count)
        delta = b_mean - mean
        total = count + n
        mean += delta * n / total
        m2 = var * count + b_var * n + np.square(delta) * count * n / total
        var[:] = m2 / total
        self.count.fill_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = (x - self.mean.float()) / torch.sqrt(self.var.float() + 1e-8)
        return out.clamp(-10.0, 10.0)


def _layer(n_in: int, n_out: int, gain: float, ortho: bool) -> nn.Linear:
    layer = nn.Linear(n_in, n_out)
    if ortho:
        nn.init.orthogonal_(layer.weight, gain)
        nn.init.zeros_(layer.bias)
    return layer


def mlp(n_in: int, hidden: tuple[int, ...], n_out: int, activation: str, out_gain: float, ortho: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [_layer(width, int(h), math.sqrt(2), ortho), ACTIVATIONS[activation]()]
        width = int(h)
    layers.append(_layer(width, n_out, out_gain, ortho))
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """Separate actor and critic MLPs on normalised observations; a diagonal Gaussian policy."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: PPOConfig, critic_extra: int = 0) -> None:
        super().__init__()
        self.obs_dim, self.act_dim, self.critic_extra = obs_dim, act_dim, critic_extra
        self.state_independent = cfg.state_independent_log_std
        self.norm_obs = cfg.norm_obs
        self.obs_rms = RunningMeanStd(obs_dim)
        out = act_dim if self.state_independent else 2 * act_dim
        n_in = obs_dim + cfg.memory_size
        self.actor = mlp(n_in, cfg.hidden, out, cfg.activation, 0.01, cfg.ortho_init)
        self.critic = mlp(n_in + critic_extra, cfg.hidden, 1, cfg.activation, 1.0, cfg.ortho_init)
        if critic_extra:  # made after the networks: a symmetric learner's state and seeds are unchanged
            self.critic_rms = RunningMeanStd(critic_extra)
            """The asymmetric critic's normaliser of its extra inputs (not in policy files)."""
        self.log_std = nn.Parameter(torch.full((act_dim,), float(cfg.init_log_std)))
        if not self.state_independent:
            with torch.no_grad():
                self.actor[-1].bias[act_dim:] = cfg.init_log_std
        self.rnn: nn.GRUCell | None = None
        if cfg.memory_size:
            self.rnn = nn.GRUCell(obs_dim, cfg.memory_size)
            if cfg.ortho_init:  # as CleanRL's ppo_atari_lstm initialises its LSTM
                for name, param in self.rnn.named_parameters():
                    nn.init.orthogonal_(param, 1.0) if "weight" in name else nn.init.zeros_(param)

    def features(self, x: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Recurrent: one GRU step from hidden state h on normalised observations x. Returns the
        actor's and critic's input, [x, h'], and the new hidden state h'."""
        assert self.rnn is not None
        h = self.rnn(x, h)
        return torch.cat((x, h), dim=-1), h

    def sequence(self, x: torch.Tensor, h0: torch.Tensor, starts: torch.Tensor) -> torch.Tensor:
        """Recurrent: the actor's and critic's inputs along sequences x (L, B, D) from hidden states
        h0 (B, H); the state is zeroed before step t > 0 where ``starts[t]`` (an episode begins there:
        h0 is already the state step 0 starts from). Returns (L, B, D + H)."""
        keep = 1.0 - starts.to(x.dtype)
        h, out = h0, []
        for t in range(x.shape[0]):
            if t > 0:
                h = h * keep[t, :, None]
            feat, h = self.features(x[t], h)
            out.append(feat)
        return torch.stack(out)

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        return self.obs_rms(obs) if self.norm_obs else obs

    def normalize_extra(self, extra: torch.Tensor) -> torch.Tensor:
        return self.critic_rms(extra) if self.norm_obs else extra

    def mean_and_log_std(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.policy_head(self.actor(x))

    def policy_head(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The Gaussian's mean and log standard deviation from the actor network's output."""
        if self.state_independent:
            return out, self.log_std.expand_as(out)
        mean, log_std = out.split(self.act_dim, dim=-1)
        return mean, log_std.clamp(-5.0, 2.0)

    def dist(self, x: torch.Tensor) -> torch.distributions.Normal:
        return self.dist_of(self.actor(x))

    def dist_of(self, actor_out: torch.Tensor) -> torch.distributions.Normal:
        """The action distribution from the actor network's output (the update's path, which runs
        the network itself)."""
        mean, log_std = self.policy_head(actor_out)
        return torch.distributions.Normal(mean, log_std.exp(), validate_args=False)

    def value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x).squeeze(-1)


class MLPPass:
    """Forward and backward of one :func:`mlp` in buffers allocated once, outside autograd.

    The same torch kernels as autograd runs for ``nn.Sequential`` (``addmm`` forward; ``mm`` for
    the weight and input gradients, a column sum for the bias, ``threshold_backward`` /
    ``tanh_backward`` through the activation), so the gradients are bit for bit autograd's. What
    it saves is the rest: a fresh allocation of every activation and gradient at each minibatch
    (profiled here, a fresh 1,024 x 256 buffer cost more than the ReLU that fills it),
    autograd's graph, and out-of-place activations. ``forward`` keeps the activations of its last
    call for ``backward``, which writes each parameter's ``.grad``. Call both with autograd off
    (``torch.no_grad`` or ``torch.inference_mode``).
    """

    def __init__(self, net: nn.Sequential, activation: str) -> None:
        self.layers = [m for m in net if isinstance(m, nn.Linear)]
        self.params = [(m.bias, m.weight) for m in self.layers]
        """Each layer's bias and weight (the parameters themselves: the optimiser updates them in place)."""
        self.tanh = activation == "tanh"
        self.rows = 0
        self.h: list[torch.Tensor] = []
        """Each layer's output (after the activation, but for the last layer)."""
        self.g: list[torch.Tensor] = []
        """The loss gradient at each hidden layer's output."""
        self.grads: list[tuple[torch.Tensor, torch.Tensor]] = []
        self.x = torch.empty(0)

    def _buffers(self, rows: int) -> None:
        if rows > self.rows:
            self.rows = rows
            self.h = [torch.empty(rows, m.out_features) for m in self.layers]
            self.g = [torch.empty(rows, m.out_features) for m in self.layers[:-1]]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The network's output for x (rows, inputs); a view of a buffer, valid until the next call."""
        rows = x.shape[0]
        self._buffers(rows)
        self.x = x
        h = x
        last = len(self.layers) - 1
        for j, (bias, weight) in enumerate(self.params):
            out = self.h[j] if rows == self.rows else self.h[j][:rows]
            torch.addmm(bias, h, weight.t(), out=out)
            if j < last:
                out.tanh_() if self.tanh else out.relu_()
            h = out
        return h

    def backward(self, grad_out: torch.Tensor) -> None:
        """Set each parameter's ``.grad`` from the loss gradient at the output of the last forward."""
        rows = grad_out.shape[0]
        if not self.grads:
            self.grads = [(torch.empty_like(m.weight), torch.empty_like(m.bias)) for m in self.layers]
        g = grad_out
        for j in range(len(self.layers) - 1, -1, -1):
            m = self.layers[j]
            gw, gb = self.grads[j]
            h_in = self.x if j == 0 else self.h[j - 1][:rows]
            torch.mm(g.t(), h_in, out=gw)
            torch.sum(g, 0, out=gb)
            m.weight.grad, m.bias.grad = gw, gb
            if j > 0:
                g_in = self.g[j - 1][:rows]
                torch.mm(g, m.weight, out=g_in)
                if self.tanh:
                    torch.ops.aten.tanh_backward.grad_input(g_in, h_in, grad_input=g_in)
                else:
                    torch.ops.aten.threshold_backward.grad_input(g_in, h_in, 0, grad_input=g_in)
                g = g_in


@dataclass
class Buffer:
    """Rollout storage on a (slot, env) grid. Flat PPO fills slot t with step t of every env; the
    H-PPO high level fills each env's slots in order, one per sub-goal interval."""

    capacity: int
    num_envs: int
    obs_dim: int
    act_dim: int
    obs: np.ndarray = field(init=False)
    actions: np.ndarray = field(init=False)
    logprobs: np.ndarray = field(init=False)
    values: np.ndarray = field(init=False)
    rewards: np.ndarray = field(init=False)
    discounts: np.ndarray = field(init=False)
    ends: np.ndarray = field(init=False)
    """True where the trajectory ends after the cell: no value flows back across it."""
    ptr: np.ndarray = field(init=False)
    """Next free slot of each env; a cell is open from add() until finish()."""

    def __post_init__(self) -> None:
        t, n = self.capacity, self.num_envs
        self.obs = np.zeros((t, n, self.obs_dim), np.float32)
        self.actions = np.zeros((t, n, self.act_dim), np.float32)
        self.logprobs = np.zeros((t, n), np.float32)
        self.values = np.zeros((t, n), np.float32)
        self.rewards = np.zeros((t, n), np.float32)
        self.discounts = np.zeros((t, n), np.float32)
        self.ends = np.zeros((t, n), np.bool_)
        self.ptr = np.zeros(n, np.int64)

    def clear(self, keep_open: np.ndarray | None = None) -> None:
        """Empty the buffer; envs in ``keep_open`` keep their open cell (added, not finished), moved
        to slot 0 so the next rollout finishes it."""
        if keep_open is not None and keep_open.any():
            envs = np.flatnonzero(keep_open)
            slots = self.ptr[envs]
            for arr in (self.obs, self.actions, self.logprobs, self.values):
                arr[0, envs] = arr[slots, envs]
        self.ptr[:] = 0

    def add(self, envs: np.ndarray, obs: np.ndarray, actions: np.ndarray, logprobs: np.ndarray,
            values: np.ndarray) -> None:
        slots = self.ptr[envs]
        if slots.size and slots.max() >= self.capacity:
            raise RuntimeError("rollout buffer full")
        self.obs[slots, envs] = obs
        self.actions[slots, envs] = actions
        self.logprobs[slots, envs] = logprobs
        self.values[slots, envs] = values

    def finish(self, envs: np.ndarray, rewards: np.ndarray, discounts: np.ndarray | float, ends: np.ndarray) -> None:
        slots = self.ptr[envs]
        self.rewards[slots, envs] = rewards
        self.discounts[slots, envs] = discounts
        self.ends[slots, envs] = ends
        self.ptr[envs] += 1

    def advantages(self, bootstrap_values: np.ndarray, gae_lambda: float) -> tuple[np.ndarray, np.ndarray]:
        """GAE over each env's closed cells; ``bootstrap_values[n]`` values the state after env n's
        last cell (ignored where that cell ends its trajectory). Returns (advantages, returns)."""
        t_max = int(self.ptr.max()) if self.num_envs else 0
        adv = np.zeros((self.capacity, self.num_envs), np.float32)
        next_value = np.asarray(bootstrap_values, np.float32).copy()
        next_adv = np.zeros(self.num_envs, np.float32)
        for t in range(t_max - 1, -1, -1):
            valid = t < self.ptr
            keep = (~self.ends[t]).astype(np.float32)
            disc = self.discounts[t]
            delta = self.rewards[t] + disc * next_value * keep - self.values[t]
            a = delta + disc * gae_lambda * keep * next_adv
            adv[t] = np.where(valid, a, 0.0)
            next_value = np.where(valid, self.values[t], next_value)
            next_adv = np.where(valid, a, next_adv)
        return adv, adv + self.values

    def valid_mask(self) -> np.ndarray:
        return np.arange(self.capacity)[:, None] < self.ptr[None, :]


@dataclass(frozen=True)
class Memory:
    """A recurrent learner's state carried from step to step and across rollouts, one row per env
    (as ``SubgoalState`` is H-PPO's): written in place by the rollout only, the record never rebound."""

    h: np.ndarray
    """(N, H) float32: the hidden state each env's next step starts from."""
    start: np.ndarray
    """(N,) bool: that next step begins an episode (h was reset to zero on done)."""

    TENSOR_NAMES: ClassVar[dict[str, str]] = {"h": "memory.h", "start": "memory.start"}
    """The checkpoint's tensor of each field."""

    @classmethod
    def zeros(cls, n: int, size: int) -> Memory:
        """n envs at their episodes' start."""
        return cls(np.zeros((n, size), np.float32), np.ones(n, np.bool_))

    def reset(self, done: np.ndarray) -> None:
        """Envs whose episode ended start the next one from a zero state."""
        self.h[done] = 0.0
        self.start[done] = True


class NonFiniteError(RuntimeError):
    """A loss or statistic became NaN or infinite; the message names it."""


class PPO:
    """One PPO learner: network, optimiser, buffer. ``act`` during collection, ``update`` after."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: PPOConfig, num_envs: int, capacity: int,
                 name: str = "", critic_extra: int = 0) -> None:
        cfg.check(name.strip() or "ppo")
        self.cfg = cfg
        self.name = name
        self.model = ActorCritic(obs_dim, act_dim, cfg, critic_extra)
        self.obs_dim, self.critic_extra = obs_dim, critic_extra
        """An asymmetric critic's buffer rows hold the normalised observation, then its normalised
        extra inputs; the actor reads the first obs_dim columns."""
        # The fused kernel is bit-for-bit deterministic on CPU and ~30 % faster than the default here.
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=cfg.learning_rate, eps=1e-5, fused=True)
        self.buffer = Buffer(capacity, num_envs, obs_dim + critic_extra, act_dim)
        act = cfg.activation
        self._act_actor, self._act_critic = MLPPass(self.model.actor, act), MLPPass(self.model.critic, act)
        """Forward passes of the rollout (buffers of one batch of envs)."""
        self._train_actor, self._train_critic = MLPPass(self.model.actor, act), MLPPass(self.model.critic, act)
        """Forward and backward passes of the update (buffers of one minibatch)."""
        self.seq_h = np.zeros((capacity, num_envs, cfg.memory_size), np.float32)
        """Recurrent: the hidden state each cell's step started from (the update's chunks start there)."""
        self.seq_start = np.zeros((capacity, num_envs), np.bool_)
        """Recurrent: the cell's step began an episode."""

    @property
    def recurrent(self) -> bool:
        return self.model.rnn is not None

    def memory(self) -> Memory:
        """A fresh recurrent state for every env of the buffer, all at an episode's start."""
        return Memory.zeros(self.buffer.num_envs, self.cfg.memory_size)

    # -- collection ------------------------------------------------------------------------------
    @torch.inference_mode()
    def act(self, obs: np.ndarray, update_stats: bool = True, memory: Memory | None = None,
            extra: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Sample actions for a batch of raw observations. Returns (normalised obs, actions,
        log-probabilities, values); the normalised obs is what the buffer stores. An asymmetric
        critic also takes its raw ``extra`` inputs (rows as obs), appended normalised to that obs.

        A recurrent learner acts on every env of its buffer at once from ``memory``: it records the
        state each env starts the step from at the buffer's next slot, then advances ``memory``.

        Inference mode and the preallocated :class:`MLPPass` keep autograd and allocations out of
        the rollout; the numbers are those of ``model.dist(x).sample()`` and ``model.value(x)``."""
        model = self.model
        x = torch.as_tensor(obs, dtype=torch.float32)
        if update_stats and self.cfg.norm_obs:
            model.obs_rms.update(x)
        xn = model.normalize(x)
        if memory is not None:
            return self._act_recurrent(xn, memory)
        action, logp = self._sample(self._act_actor.forward(xn))
        if self.critic_extra:
            xn = torch.cat((xn, self._extra(extra, update_stats)), dim=1)
        value = self._act_critic.forward(xn)[:, 0].clone()
        return xn.numpy(), action.numpy(), logp.numpy(), value.numpy()

    def _extra(self, extra: np.ndarray | None, update_stats: bool = False) -> torch.Tensor:
        """An asymmetric critic's extra inputs, normalised (its statistics updated in collection)."""
        if extra is None:
            raise RuntimeError("this learner's critic is asymmetric: give it its extra inputs")
        e = torch.as_tensor(extra, dtype=torch.float32)
        if update_stats and self.cfg.norm_obs:
            self.model.critic_rms.update(e)
        return self.model.normalize_extra(e)

    def _act_recurrent(self, xn: torch.Tensor, memory: Memory) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        slot = int(self.buffer.ptr[0])
        if len(xn) != self.buffer.num_envs or (self.buffer.ptr != slot).any():
            raise RuntimeError("a recurrent learner acts on all envs of its buffer at once")
        self.seq_h[slot] = memory.h
        self.seq_start[slot] = memory.start
        feat, h = self.model.features(xn, torch.from_numpy(memory.h))
        action, logp = self._sample(self._act_actor.forward(feat))
        value = self._act_critic.forward(feat)[:, 0].clone()
        memory.h[:] = h.numpy()
        memory.start[:] = False
        return xn.numpy(), action.numpy(), logp.numpy(), value.numpy()

    @torch.inference_mode()
    def value(self, obs: np.ndarray, hidden: np.ndarray | None = None, extra: np.ndarray | None = None) -> np.ndarray:
        """Values of raw observations; a recurrent learner's from ``hidden``, the (rows, H) state the
        step that sees them starts from; an asymmetric critic's with its raw ``extra`` inputs."""
        if len(obs) == 0:
            return np.zeros(0, np.float32)
        xn = self.model.normalize(torch.as_tensor(obs, dtype=torch.float32))
        if hidden is not None:
            xn = self.model.features(xn, torch.as_tensor(hidden, dtype=torch.float32))[0]
        if self.critic_extra:
            xn = torch.cat((xn, self._extra(extra)), dim=1)
        return self._act_critic.forward(xn)[:, 0].clone().numpy()

    def _sample(self, actor_out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Actions and their log-probabilities: ``Normal.sample`` and ``Normal.log_prob`` written
        out, the same operations in the same order, without the distribution object's overhead."""
        mean, log_std = self.model.policy_head(actor_out)
        std = log_std.exp()
        action = torch.normal(mean, std)
        logp = -((action - mean) ** 2) / (2 * std**2) - std.log() - _LOG_SQRT_2PI
        return action, logp.sum(-1)

    # -- learning --------------------------------------------------------------------------------
    def set_lr_fraction(self, frac: float) -> None:
        lr = self.cfg.learning_rate * (frac if self.cfg.anneal_lr else 1.0)
        for group in self.optimizer.param_groups:
            group["lr"] = lr

    def update(self, bootstrap_values: np.ndarray, generator: torch.Generator,
               keep_open: np.ndarray | None = None) -> dict[str, float]:
        """PPO update on the closed cells of the buffer, then clear it (keeping the open cells of
        ``keep_open``). Returns CleanRL's metrics.

        Each epoch gathers its shuffled copy of the rollout once, so a minibatch is a slice. The
        two networks run forward and backward in :class:`MLPPass`; autograd differentiates only
        the loss with respect to their outputs (and the log-std). The arithmetic is the plain
        autograd update's, bit for bit (``tests/test_engine.py``)."""
        if self.recurrent:
            return self._update_recurrent(bootstrap_values, generator)
        cfg, buf = self.cfg, self.buffer
        adv, ret = buf.advantages(bootstrap_values, cfg.gae_lambda)
        mask = buf.valid_mask()
        n = int(mask.sum())
        if n == 0:
            buf.clear(keep_open)
            return {}
        b_obs = torch.as_tensor(buf.obs[mask])
        b_act = torch.as_tensor(buf.actions[mask])
        b_logp = torch.as_tensor(buf.logprobs[mask])
        b_adv = torch.as_tensor(adv[mask])
        b_ret = torch.as_tensor(ret[mask])
        b_val = torch.as_tensor(buf.values[mask])
        _check_finite(f"{self.name}rollout returns", b_ret)
        columns = (b_obs, b_act, b_logp, b_adv, b_ret, b_val)
        shuffled = tuple(torch.empty_like(c) for c in columns)
        mb_size = max(1, math.ceil(n / cfg.num_minibatches))
        clipfracs, approx_kl, old_approx_kl = [], torch.tensor(0.0), torch.tensor(0.0)
        pg_loss = v_loss = entropy = torch.tensor(0.0)
        params = list(self.model.parameters())
        actor, critic = self._train_actor, self._train_critic
        for _epoch in range(cfg.update_epochs):
            perm = torch.randperm(n, generator=generator)
            for column, out in zip(columns, shuffled, strict=True):
                torch.index_select(column, 0, perm, out=out)
            for start in range(0, n, mb_size):
                mb_obs, mb_act, mb_logp, mb_adv, mb_ret, mb_val = (c[start:start + mb_size] for c in shuffled)
                with torch.no_grad():
                    actor_in = mb_obs[:, :self.obs_dim] if self.critic_extra else mb_obs
                    actor_out = actor.forward(actor_in).detach().requires_grad_()
                    critic_out = critic.forward(mb_obs).detach().requires_grad_()
                loss, pg_loss, v_loss, entropy, approx_kl, old_approx_kl = self._loss(
                    actor_out, critic_out, mb_act, mb_logp, mb_adv, mb_ret, mb_val, clipfracs)
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                with torch.no_grad():
                    actor.backward(actor_out.grad)
                    critic.backward(critic_out.grad)
                if cfg.max_grad_norm > 0:
                    norm = nn.utils.clip_grad_norm_(params, cfg.max_grad_norm, foreach=True)
                    if not math.isfinite(norm.item()):
                        _check_finite(f"{self.name}gradient norm", norm)
                self.optimizer.step()
            if cfg.target_kl is not None and approx_kl.item() > cfg.target_kl:
                break
        buf.clear(keep_open)
        return self._metrics(b_val, b_ret, (pg_loss, v_loss, entropy, approx_kl, old_approx_kl), clipfracs, n)

    def _loss(self, actor_out, critic_out, mb_act, mb_logp, mb_adv, mb_ret, mb_val, clipfracs: list[float]):
        """The clipped surrogate, value and entropy loss of one minibatch from the networks' outputs.
        Returns (loss, policy loss, value loss, entropy, approx KL, old approx KL); appends the clip
        fraction to ``clipfracs``."""
        cfg = self.cfg
        dist = self.model.dist_of(actor_out)
        new_logp = dist.log_prob(mb_act).sum(-1)
        entropy = dist.entropy().sum(-1).mean()
        new_value = critic_out.squeeze(-1)
        log_ratio = new_logp - mb_logp
        ratio = log_ratio.exp()
        with torch.no_grad():
            old_approx_kl = (-log_ratio).mean()
            approx_kl = ((ratio - 1) - log_ratio).mean()
            clipfracs.append(((ratio - 1.0).abs() > cfg.clip_coef).float().mean().item())
        if cfg.norm_adv and len(mb_adv) > 1:
            mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
        pg_loss = torch.max(-mb_adv * ratio,
                            -mb_adv * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)).mean()
        if cfg.clip_vloss:
            v_clipped = mb_val + (new_value - mb_val).clamp(-cfg.clip_coef, cfg.clip_coef)
            v_loss = 0.5 * torch.max((new_value - mb_ret).square(), (v_clipped - mb_ret).square()).mean()
        else:
            v_loss = 0.5 * (new_value - mb_ret).square().mean()
        loss = pg_loss - cfg.ent_coef * entropy + cfg.vf_coef * v_loss
        if not math.isfinite(loss.item()):  # then one of its terms is: name the first
            for label, value in (("policy_loss", pg_loss), ("value_loss", v_loss), ("entropy", entropy)):
                _check_finite(f"{self.name}losses/{label}", value)
            _check_finite(f"{self.name}loss", loss)
        return loss, pg_loss, v_loss, entropy, approx_kl, old_approx_kl

    def _metrics(self, b_val: torch.Tensor, b_ret: torch.Tensor, last: tuple, clipfracs: list[float],
                 n: int) -> dict[str, float]:
        pg_loss, v_loss, entropy, approx_kl, old_approx_kl = last
        y_pred, y_true = b_val.numpy(), b_ret.numpy()
        var_y = float(np.var(y_true))
        explained = math.nan if var_y == 0 else 1.0 - float(np.var(y_true - y_pred)) / var_y
        return {
            "value_loss": v_loss.item(),
            "policy_loss": pg_loss.item(),
            "entropy": entropy.item(),
            "old_approx_kl": old_approx_kl.item(),
            "approx_kl": approx_kl.item(),
            "clipfrac": float(np.mean(clipfracs)) if clipfracs else 0.0,
            "explained_variance": explained,
            "learning_rate": self.optimizer.param_groups[0]["lr"],
            "samples": float(n),
        }

    def _update_recurrent(self, bootstrap_values: np.ndarray, generator: torch.Generator) -> dict[str, float]:
        """The recurrent update: truncated back-propagation through time over chunks of
        ``bptt_steps`` steps of one env, each started from the hidden state the rollout recorded
        there, the state zeroed inside a chunk where an episode began; minibatches are sets of
        whole chunks (as CleanRL's ppo_atari_lstm takes whole envs and SB3-contrib's RecurrentPPO
        sequences). The loss is :meth:`_loss` on the valid steps; autograd runs the whole backward."""
        cfg, buf = self.cfg, self.buffer
        steps = int(buf.ptr[0])
        if (buf.ptr != steps).any():
            raise RuntimeError("a recurrent learner's buffer holds the same steps of every env")
        if steps == 0:
            buf.clear()
            return {}
        adv, ret = buf.advantages(bootstrap_values, cfg.gae_lambda)
        length = min(cfg.bptt_steps, steps)
        n_chunks = math.ceil(steps / length)
        pad = n_chunks * length

        def chunks(a: np.ndarray) -> torch.Tensor:
            """(slots, envs, ...) -> (length, chunks x envs, ...), zero-padded past the rollout's end."""
            out = np.zeros((pad, *a.shape[1:]), a.dtype)
            out[:steps] = a[:steps]
            out = out.reshape(n_chunks, length, *a.shape[1:]).swapaxes(0, 1)
            return torch.as_tensor(out.reshape(length, n_chunks * a.shape[1], *a.shape[2:]))

        valid = chunks(np.ones((steps, buf.num_envs), np.bool_))
        c_obs, c_act, c_logp = chunks(buf.obs), chunks(buf.actions), chunks(buf.logprobs)
        c_adv, c_ret, c_val = chunks(adv), chunks(ret), chunks(buf.values)
        c_start = chunks(self.seq_start)
        c_h0 = chunks(self.seq_h)[0]
        _check_finite(f"{self.name}rollout returns", c_ret[valid])
        total = c_h0.shape[0]
        mb_size = max(1, math.ceil(total / cfg.num_minibatches))
        clipfracs: list[float] = []
        last: tuple = (torch.tensor(0.0),) * 5
        params = list(self.model.parameters())
        for _epoch in range(cfg.update_epochs):
            perm = torch.randperm(total, generator=generator)
            for start in range(0, total, mb_size):
                idx = perm[start:start + mb_size]
                ok = valid[:, idx]
                feat = self.model.sequence(c_obs[:, idx], c_h0[idx], c_start[:, idx])[ok]
                loss, *last = self._loss(self.model.actor(feat), self.model.critic(feat), c_act[:, idx][ok],
                                         c_logp[:, idx][ok], c_adv[:, idx][ok], c_ret[:, idx][ok],
                                         c_val[:, idx][ok], clipfracs)
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.max_grad_norm > 0:
                    norm = nn.utils.clip_grad_norm_(params, cfg.max_grad_norm, foreach=True)
                    if not math.isfinite(norm.item()):
                        _check_finite(f"{self.name}gradient norm", norm)
                self.optimizer.step()
            if cfg.target_kl is not None and last[3].item() > cfg.target_kl:
                break
        buf.clear()
        return self._metrics(c_val[valid], c_ret[valid], tuple(last), clipfracs, steps * buf.num_envs)

    # -- state for checkpoints ----------------------------------------------------------------------
    def tensors(self, prefix: str) -> dict[str, torch.Tensor]:
        """Weights, normaliser and Adam state as flat named tensors (for safetensors)."""
        out = {f"{prefix}model.{k}": v.detach().clone().contiguous() for k, v in self.model.state_dict().items()}
        state = self.optimizer.state_dict()
        for idx, slot in state["state"].items():
            for key, value in slot.items():
                out[f"{prefix}adam.{idx}.{key}"] = torch.as_tensor(value).clone().contiguous()
        return out

    def load_tensors(self, tensors: dict[str, torch.Tensor], prefix: str) -> None:
        model = {k[len(prefix) + 6:]: v for k, v in tensors.items() if k.startswith(prefix + "model.")}
        self.model.load_state_dict(model, strict=True)
        state = self.optimizer.state_dict()
        slots: dict[int, dict[str, torch.Tensor]] = {}
        for k, v in tensors.items():
            if k.startswith(prefix + "adam."):
                idx, key = k[len(prefix) + 5:].split(".", 1)
                slots.setdefault(int(idx), {})[key] = v
        state["state"] = slots
        self.optimizer.load_state_dict(state)


def _check_finite(name: str, value: torch.Tensor) -> None:
    if not torch.isfinite(value).all():
        bad = value[~torch.isfinite(value)].flatten()[0].item() if value.dim() else value.item()
        raise NonFiniteError(f"{name} became {bad} (non-finite); training stopped")
