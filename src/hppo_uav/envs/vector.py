"""The batched environment: N UAVs in one set of arrays, with Gymnasium's vector API and autoreset.

This class owns the state arrays; ``hppo_uav.world.physics`` steps them. ``ManeuverEnv`` (the
single environment) is this class with ``num_envs=1``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from hppo_uav.errors import UserError
from hppo_uav.world import physics
from hppo_uav.world.config import TRACKED_THREAT_FEATURES, WorldConfig
from hppo_uav.world.physics import TERM_NAMES
from hppo_uav.world.scenario import (
    FixedMap,
    GeneratorDraws,
    GeneratorSpec,
    Scenario,
    load_scenario,
    map_polygon_arrays,
)


def resolve_config(config: WorldConfig | dict[str, Any] | None, overrides: dict[str, Any]) -> WorldConfig:
    """A WorldConfig from an object, a dict of field values, or None, plus keyword overrides.

    ``variant="rich"`` (or ``"paper"``, the default) starts from a named variant of
    ``WorldConfig.variant``; ``config`` and the other overrides then replace its fields.
    """
    overrides = dict(overrides)
    variant = overrides.pop("variant", None)
    if isinstance(config, WorldConfig):
        if variant is not None:
            raise UserError("give either config=WorldConfig(...) or variant=..., not both")
        if not overrides:
            return config
        values = {f: getattr(config, f) for f in config.__dataclass_fields__}
    else:
        values = {} if variant is None else dict(WorldConfig.variant(variant).__dict__)
        values.update(config or {})
    values.update(overrides)
    return WorldConfig.from_dict(values)


def observation_bounds(cfg: WorldConfig, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Per-entry bounds of the observation (see ``physics._observe_one`` for the layout)."""
    arena_length_m, arena_width_m = scenario.arena.length_m, scenario.arena.width_m
    if isinstance(scenario, GeneratorSpec):
        threat_speed = scenario.threat_speed_mps if scenario.n_moving else 0.0
    else:
        threat_speed = max((math.hypot(t.vx_mps, t.vy_mps) for t in scenario.moving_threats), default=0.0)
    # threat randomisation (disturbances) draws speeds up to (1 + jitter) times the scenario's
    vel = threat_speed * (1.0 + cfg.disturbances.threat_speed_jitter_frac) / cfg.max_speed_mps
    # An out-of-bounds final position lies at most one step outside the arena.
    over_x = cfg.max_speed_mps * cfg.dt_s / arena_length_m
    over_y = cfg.max_speed_mps * cfg.dt_s / arena_width_m
    layout = cfg.observation_layout()
    low = np.zeros(cfg.frame_size())
    high = np.ones(cfg.frame_size())
    low[0:3] = (-over_x, -over_y, cfg.min_speed_mps / cfg.max_speed_mps)
    high[0:2] = (1 + over_x, 1 + over_y)
    for part in ("heading", "bearing"):
        low[layout[part]] = -1.0
    if "ray_velocities" in layout:
        low[layout["ray_velocities"]] = -vel
        high[layout["ray_velocities"]] = vel
    if "ray_closing_speed" in layout:  # |UAV velocity - threat velocity| <= V_max + threat speed
        low[layout["ray_closing_speed"]] = -1.0 - vel
        high[layout["ray_closing_speed"]] = 1.0 + vel
    if "target_distance" in layout:
        high[layout["target_distance"]] = 1.0 + max(over_x, over_y)
    if "tracked_threats" in layout:  # per threat: edge, bearing cos, sin, radius, velocity forward, left, present
        lo, hi = [-1.0, -1.0, -1.0, 0.0, -vel, -vel, 0.0], [1.0, 1.0, 1.0, 1.0, vel, vel, 1.0]
        assert len(lo) == len(hi) == TRACKED_THREAT_FEATURES
        low[layout["tracked_threats"]] = np.tile(lo, cfg.tracked_threats)
        high[layout["tracked_threats"]] = np.tile(hi, cfg.tracked_threats)
    k = cfg.frame_stack  # every frame has the same bounds
    return np.tile(low, k).astype(np.float32), np.tile(high, k).astype(np.float32)


CRITIC_THREAT_FEATURES = 7
"""Entries per threat of ``true_threats``."""


def true_threats(state: physics.WorldState, k: int, detection_m: float, max_speed_mps: float,
                 rows: np.ndarray | None = None) -> np.ndarray:
    """The true list of each UAV's ``k`` nearest circular threats (by edge distance, nearest
    first), seen or not: what an asymmetric critic sees in training and no policy ever does.

    Per threat, in the UAV's body frame (x forward, y left): the centre's offset x, y / detection
    range; the radius / detection range; the velocity forward, left / V_max; the edge distance /
    detection range (negative inside); 1 for a threat (0: an empty slot, all its entries 0).
    Returns (rows, k * CRITIC_THREAT_FEATURES) float32; ``rows`` None: every env."""
    sel = slice(None) if rows is None else np.asarray(rows)
    pos, heading = state.pos[sel], state.heading[sel]
    rel = state.threat_pos[sel] - pos[:, None, :]
    radius = state.threat_radius[sel]
    present = radius > 0.0
    edge = np.where(present, np.hypot(rel[..., 0], rel[..., 1]) - radius, np.inf)
    order = np.argsort(edge, axis=1, kind="stable")[:, :k]
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    vel = state.threat_vel[sel]
    parts = (
        (rel[..., 0] * c + rel[..., 1] * s) / detection_m,
        (-rel[..., 0] * s + rel[..., 1] * c) / detection_m,
        radius / detection_m,
        (vel[..., 0] * c + vel[..., 1] * s) / max_speed_mps,
        (-vel[..., 0] * s + vel[..., 1] * c) / max_speed_mps,
        np.where(present, edge, 0.0) / detection_m,
        present.astype(np.float64),
    )
    feats = np.stack([np.take_along_axis(a, order, axis=1) for a in parts], axis=-1)
    feats *= np.take_along_axis(present, order, axis=1)[..., None]
    out = np.zeros((len(pos), k, CRITIC_THREAT_FEATURES), np.float32)
    out[:, :feats.shape[1]] = feats
    return out.reshape(len(pos), k * CRITIC_THREAT_FEATURES)


class ManeuverVectorEnv(VectorEnv):
    """N independent UAV maneuvering episodes stepped as one array program.

    Args:
        num_envs: batch size N.
        scenario: a preset name (``paper-5``, ``paper-10``, ``paper-15``), a YAML file path, or a
            ``FixedMap`` / ``GeneratorSpec``.
        config: a ``WorldConfig`` or a dict of its fields; keyword ``overrides`` replace fields.
        seed: the seed used by the first ``reset()`` that is given none (sub-env i gets seed + i).
        autoreset_mode: Gymnasium's ``AutoresetMode`` (NEXT_STEP by default, as Gymnasium).
        copy: return copies of the observation buffer (True) or the buffer itself.
        critic_threats: k > 0 adds ``info["final_true_threats"]`` (N, 7 k) in SAME_STEP mode, the
            ``true_threats`` of each ended sub-env's final state (masked by ``_final_true_threats``);
            ``true_threats()`` gives the current ones (for an asymmetric critic in training).

    Actions are in [-1, 1]^2 and scale to (a / a_max, omega / omega_max). ``info`` holds, per
    sub-env: ``event`` (codes of ``EVENT_NAMES``), ``reward_terms`` (the unweighted R_app, R_safe,
    R_mot, R_p, R_s), ``cost`` (1 when the keep-out margin was violated or the arena left),
    ``clearance_m`` (closest approach to a threat edge during the step) and ``is_success``.
    """

    def __init__(self, num_envs: int = 1, scenario: str | Scenario = "paper-5",
                 config: WorldConfig | dict[str, Any] | None = None, *, seed: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, copy: bool = True,
                 render_mode: str | None = None, critic_threats: int = 0, **overrides: Any) -> None:
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise UserError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if not isinstance(critic_threats, (int, np.integer)) or critic_threats < 0:
            raise UserError(f"critic_threats must be an integer >= 0, got {critic_threats!r}")
        self.critic_threats = int(critic_threats)
        if render_mode is not None:
            raise UserError("the vector env does not render; use ManeuverEnv(render_mode='rgb_array')")
        self.scenario: Scenario = load_scenario(scenario)
        self.config = resolve_config(config, overrides)
        if self.scenario.disturbances is not None and not self.config.disturbances.active:
            self.config = dataclasses.replace(self.config, disturbances=self.scenario.disturbances)
        self.num_envs = int(num_envs)
        self.copy = copy
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {"autoreset_mode": self.autoreset_mode, "render_modes": []}
        self.render_mode = None

        cfg = self.config
        arena = self.scenario.arena
        low, high = observation_bounds(cfg, self.scenario)
        self.single_observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        n, k = self.num_envs, max(1, self.scenario.n_threats)
        self._params = physics.pack_params(cfg, arena.length_m, arena.width_m)
        parallel = self.num_envs >= physics.PARALLEL_MIN_BATCH
        self._step_kernel = physics.step_kernel if parallel else physics.step_kernel_serial
        self._rays = physics.Rays.of(cfg)
        self._verifier = None
        """The planner that checks the layouts of a ``verified`` generator (made at its first use)."""
        self.state = physics.WorldState.zeros(n, k, cfg.initial_speed_mps, self.scenario.n_polygons,
                                              self.scenario.n_polygon_edges)
        """The world's arrays (``physics.WorldState``); ``pos``, ``speed`` and the others are its fields."""
        self.outputs = physics.StepOutputs.zeros(n, cfg.frame_size())
        """The last step's outputs (``physics.StepOutputs``), written in place."""
        self._frames = (np.zeros((n, cfg.observation_size()), dtype=np.float32) if cfg.frame_stack > 1
                        else self.outputs.obs)
        """The observation handed out: the kernels' frame, or the stack of the last frames (frame_stack)."""
        self._needs_reset = np.zeros(n, dtype=np.bool_)
        self._all = np.ones(n, dtype=np.bool_)
        self._started = False
        self._default_seed = seed
        self._rngs: list[np.random.Generator] | None = None
        # Disturbances (all off by default): their settings, each env's random stream, the wind,
        # the gusts, the delay line and the command applied after the delay.
        self.disturbed = cfg.disturbances.active
        self._dist_params = physics.pack_disturbances(cfg)
        self.disturbance_state = physics.DisturbanceState.zeros(n, cfg.disturbances.action_delay_steps)
        """The disturbances' arrays (``physics.DisturbanceState``)."""
        # The kernels' flat argument lists, made once (the arrays are only ever written in place).
        extra = (self.disturbance_state,) if self.disturbed else ()
        self._step_arrays = physics.kernel_arrays(self._rays, self.state, self.outputs, *extra)
        self._start_arrays = physics.kernel_arrays(self._rays, self.state, self.outputs.obs, *extra)
        self.generator_stats = np.zeros(3, dtype=np.int64)
        """[accepted layouts, draws rejected by the path check, threat redraws]."""
        self.layout_member = np.zeros(n, dtype=np.int64)
        """Which of a mixture's plain generators (``GeneratorSpec.leaves``) drew each env's layout (0 otherwise)."""
        if isinstance(self.scenario, GeneratorSpec):
            self._gen: GeneratorDraws | None = GeneratorDraws(self.scenario, cfg.initial_speed_mps)
        else:
            self._gen = None
            self._map_state = _map_arrays(self.scenario, cfg, k)
            self._map_polygons = map_polygon_arrays(self.scenario)

    # -- Gymnasium API ----------------------------------------------------------------------

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env, or only those in ``options["reset_mask"]``.

        ``seed``: an int (sub-env i gets seed + i) or one seed per sub-env.
        """
        if seed is not None or self._rngs is None:
            self._seed(seed if seed is not None else self._default_seed)
        mask = None if options is None else options.get("reset_mask")
        if mask is None:
            idx = np.arange(self.num_envs)
        else:
            mask = np.asarray(mask, dtype=np.bool_)
            if mask.shape != (self.num_envs,):
                raise ValueError(f"reset_mask must have shape ({self.num_envs},), got {mask.shape}")
            idx = np.flatnonzero(mask)
        self._reset_envs(idx)
        self._started = True
        return self._out(self._frames), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {actions.shape}")
        if not np.isfinite(actions).all():
            raise ValueError("actions must be finite; got NaN or inf for sub-envs "
                             + ", ".join(map(str, np.flatnonzero(~np.isfinite(actions).all(axis=1)))))
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED and self._needs_reset.any():
            raise gym.error.ResetNeeded(
                "sub-envs " + ", ".join(map(str, np.flatnonzero(self._needs_reset)))
                + " ended; reset them with reset(options={'reset_mask': ...})")
        pending = np.flatnonzero(self._needs_reset) if mode == AutoresetMode.NEXT_STEP else np.zeros(0, np.int64)
        active = ~self._needs_reset if pending.size else self._all
        out = self.outputs
        if self.disturbed:
            kernel = (physics.step_disturbed_kernel if self.num_envs >= physics.PARALLEL_MIN_BATCH
                      else physics.step_disturbed_kernel_serial)
            kernel(active, actions, self._params, self._dist_params, *self._step_arrays)
        else:
            self._step_kernel(active, actions, self._params, *self._step_arrays)
        self._push_frames(active)
        if pending.size:
            self._reset_envs(pending)
            for arr in (out.reward, out.terms, out.cost, out.event, out.clearance):
                arr[pending] = 0
            out.terminated[pending] = False
            out.truncated[pending] = False
        done = out.terminated | out.truncated
        values = self._info_values()
        info = _with_masks(values, active)
        obs = self._out(self._frames)
        if mode == AutoresetMode.SAME_STEP and done.any():
            ended = np.flatnonzero(done)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in ended:
                final_obs[i] = obs[i].copy()
            info["final_info"], info["_final_info"] = _with_masks(values, done), done.copy()
            info["final_obs"], info["_final_obs"] = final_obs, done.copy()
            if self.critic_threats:
                final_threats = np.zeros((self.num_envs, self.critic_threats * CRITIC_THREAT_FEATURES), np.float32)
                final_threats[ended] = self.true_threats(ended)
                info["final_true_threats"], info["_final_true_threats"] = final_threats, done.copy()
            self._reset_envs(ended)
            obs = self._out(self._frames)
            self._needs_reset[:] = False
        else:
            self._needs_reset[:] = done
        return obs, out.reward.copy(), out.terminated.copy(), out.truncated.copy(), info

    def true_threats(self, rows: np.ndarray | None = None) -> np.ndarray:
        """``true_threats`` of the sub-envs ``rows`` (None: all) now, ``critic_threats`` of them
        (the scenario's threat slots when 0)."""
        k = self.critic_threats or self.state.threat_radius.shape[1]
        return true_threats(self.state, k, self.config.detection_range_m, self.config.max_speed_mps, rows)

    # -- internals -----------------------------------------------------------------------------

    def _seed(self, seed: int | list[int | None] | None) -> None:
        if seed is None:
            self._rngs = [np.random.default_rng(s) for s in np.random.SeedSequence().spawn(self.num_envs)]
        else:
            if isinstance(seed, (int, np.integer)):
                seeds: list[int | None] = [int(seed) + i for i in range(self.num_envs)]
            else:
                seeds = list(seed)
                if len(seeds) != self.num_envs:
                    raise ValueError(f"expected {self.num_envs} seeds, got {len(seeds)}")
            self._rngs = [np.random.default_rng(s) for s in seeds]
        for i, rng in enumerate(self._rngs):
            self.disturbance_state.rng[i] = _disturbance_seed(rng)

    def get_state(self) -> tuple[dict[str, np.ndarray], list[dict]]:
        """Everything needed to continue exactly from here: the world arrays and the bit-generator
        state of each sub-env's layout stream (for resumable training)."""
        if self._rngs is None:
            self._seed(self._default_seed)
        assert self._rngs is not None
        arrays = {name: array.copy() for name, array in self._state_arrays().items()}
        return arrays, [rng.bit_generator.state for rng in self._rngs]

    def _state_arrays(self) -> dict[str, np.ndarray]:
        """The arrays of ``get_state`` by their saved names (the names of the earlier checkpoints)."""
        arrays = {**self.state._asdict(), "obs": self.outputs.obs, "needs_reset": self._needs_reset,
                  "generator_stats": self.generator_stats}
        if not self.scenario.n_polygons:  # a circle world saves what it saved before polygons came
            arrays = {name: a for name, a in arrays.items() if not name.startswith("poly_")}
        if self.disturbed:
            d = self.disturbance_state
            arrays |= {"dist_rng": d.rng, "wind_mps": d.wind, "gust_mps": d.gust, "delay_buffer": d.delay_buffer}
        if self.config.frame_stack > 1:
            arrays["frames"] = self._frames
        return arrays

    def set_state(self, arrays: dict[str, np.ndarray], rng_states: list[dict]) -> None:
        """Restore what ``get_state`` returned (shapes must match this env's)."""
        if len(rng_states) != self.num_envs:
            raise ValueError(f"state holds {len(rng_states)} sub-envs, this env has {self.num_envs}")
        for name, target in self._state_arrays().items():
            if name not in arrays:
                raise ValueError(f"state lacks array {name} (saved without disturbances?)")
            value = np.asarray(arrays[name])
            if value.shape != target.shape:
                raise ValueError(f"state array {name} has shape {value.shape}, expected {target.shape}")
            target[...] = value
        rngs = []
        for state in rng_states:
            rng = np.random.default_rng()
            rng.bit_generator.state = state
            rngs.append(rng)
        self._rngs = rngs
        self._started = True

    def set_rng(self, i: int, rng: np.random.Generator) -> None:
        """Use ``rng`` for sub-env i's layouts (the single env hands over Gymnasium's np_random)."""
        if self._rngs is None:
            self._seed(None)
        assert self._rngs is not None
        if rng is not self._rngs[i]:
            self.disturbance_state.rng[i] = _disturbance_seed(rng)
        self._rngs[i] = rng

    VERIFY_DRAWS = 100
    """Most layouts drawn for one reset of a ``verified`` generator before giving up."""

    def _keep_verified(self, idx: np.ndarray) -> None:
        """Draw again, env by env, every fresh layout the full-knowledge planner does not solve."""
        from hppo_uav.controllers.planner import Planner  # it depends on the world only

        if self._verifier is None:
            arena = self.scenario.arena
            self._verifier = Planner(self.config, (arena.length_m, arena.width_m))
        assert self._rngs is not None
        for i in idx:
            for _ in range(self.VERIFY_DRAWS):
                if self._verifier.plan(self.pos[i], self.speed[i], self.heading[i], self.target[i], self.threat_pos[i],
                                       self.threat_vel[i], self.threat_radius[i],
                                       polygons=tuple(a[i] for a in self.state.polygons)).found:
                    break
                self._draw(np.array([i]))
            else:
                raise UserError(f"scenario {self.scenario.name}: no layout the planner solves in "
                                f"{self.VERIFY_DRAWS} draws; loosen the generator settings or drop verified")

    def _draw(self, idx: np.ndarray) -> None:
        """Fresh generated layouts for the envs idx (``GeneratorDraws.draw``)."""
        assert self._gen is not None and self._rngs is not None
        self._gen.draw(self._rngs, idx, self.pos, self.speed, self.heading, self.target, self.threat_pos,
                       self.threat_vel, self.threat_radius, self.generator_stats, self.state.polygons,
                       self.layout_member)

    def set_generator_weights(self, weights) -> None:
        """The shares with which a mixture's plain generators (``scenario.leaves()``, in that order)
        are drawn from the next reset on: a curriculum changes them between resets without rebuilding
        the env. Episodes under way keep their layouts."""
        if self._gen is None:
            raise UserError(f"scenario {self.scenario.name} is a fixed map: it has no generator weights")
        self._gen.set_weights(weights)

    def _reset_envs(self, idx: np.ndarray) -> None:
        if idx.size == 0:
            return
        if self._gen is not None:
            self._draw(idx)
            if self._gen.verified:
                self._keep_verified(idx)
        else:
            pos, speed, heading, target, tpos, tvel, trad = self._map_state
            self.pos[idx] = pos
            self.speed[idx] = speed
            self.heading[idx] = heading
            self.target[idx] = target
            self.threat_pos[idx] = tpos
            self.threat_vel[idx] = tvel
            self.threat_radius[idx] = trad
            if self.scenario.n_polygons:
                for mine, theirs in zip(self.state.polygons, self._map_polygons, strict=True):
                    mine[idx] = theirs
        self.steps[idx] = 0
        self._needs_reset[idx] = False
        small = idx.size < physics.PARALLEL_MIN_BATCH
        if self.disturbed:
            observe = physics.observe_disturbed_kernel_serial if small else physics.observe_disturbed_kernel
            observe(idx.astype(np.int64), self._params, self._dist_params, *self._start_arrays)
        else:
            observe = physics.observe_kernel_serial if small else physics.observe_kernel
            observe(idx.astype(np.int64), self._params, *self._start_arrays)
        if self.config.frame_stack > 1:  # a fresh episode: every slot holds its first frame
            self._frames[idx] = np.tile(self.outputs.obs[idx], self.config.frame_stack)

    def _push_frames(self, stepped: np.ndarray) -> None:
        """After a step: the new frame in front of the stack of each env that stepped, the oldest out."""
        if self.config.frame_stack == 1:
            return
        frame = self.outputs.obs
        d = frame.shape[1]
        rows = np.flatnonzero(stepped)
        self._frames[rows, d:] = self._frames[rows, :-d]
        self._frames[rows, :d] = frame[rows]

    def _info_values(self) -> dict[str, Any]:
        """This step's info values for every sub-env (copies of the output buffers)."""
        out = self.outputs
        return {
            "event": out.event.copy(),
            "reward_terms": {name: out.terms[:, j].copy() for j, name in enumerate(TERM_NAMES)},
            "cost": out.cost.copy(),
            "clearance_m": out.clearance.copy(),
            "is_success": out.event == physics.EV_ARRIVAL,
        }

    def _out(self, arr: np.ndarray) -> np.ndarray:
        return arr.copy() if self.copy else arr

    @property
    def threats_avoided(self) -> np.ndarray:
        """Threats counted as avoided so far in each sub-env's episode."""
        return self.state.avoided.sum(axis=1)

    # The world's arrays by name (views of ``state``, written in place by the kernels).
    pos = property(lambda self: self.state.pos, doc="(N, 2) positions, m.")
    speed = property(lambda self: self.state.speed, doc="(N,) speeds, m/s.")
    heading = property(lambda self: self.state.heading, doc="(N,) headings, rad in (-pi, pi].")
    steps = property(lambda self: self.state.steps, doc="(N,) steps flown in the episode.")
    target = property(lambda self: self.state.target, doc="(N, 2) targets, m.")
    threat_pos = property(lambda self: self.state.threat_pos, doc="(N, K, 2) threat centres, m.")
    threat_vel = property(lambda self: self.state.threat_vel, doc="(N, K, 2) threat velocities, m/s.")
    threat_radius = property(lambda self: self.state.threat_radius, doc="(N, K) threat radii, m (0: empty slot).")
    wind_mps = property(lambda self: self.disturbance_state.wind,
                        doc="(N, 2) constant wind of each sub-env's episode (m/s, world frame).")
    gust_mps = property(lambda self: self.disturbance_state.gust,
                        doc="(N, 2) current gust of each sub-env (m/s); the wind felt is wind_mps + gust_mps.")


def _disturbance_seed(rng: np.random.Generator) -> np.uint64:
    """The start of a sub-env's disturbance stream, derived from its layout stream's current state
    without drawing from it (so the layouts stay those of the seed)."""
    state = repr(rng.bit_generator.state).encode()
    return np.uint64(int.from_bytes(hashlib.sha256(state).digest()[:8], "little"))


def _with_masks(values: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """Gymnasium's vector info: each key with its ``_key`` mask (here False for sub-envs that were
    only reset in this step), nested dicts alike. The value arrays are shared, not copied."""
    mask = mask.copy()
    out: dict[str, Any] = {}
    for key, value in values.items():
        out[key] = _with_masks(value, mask) if isinstance(value, dict) else value
        out[f"_{key}"] = mask
    return out


def _map_arrays(m: FixedMap, cfg: WorldConfig, k: int) -> tuple:
    threats = m.static_threats + m.moving_threats
    tpos = np.zeros((k, 2))
    tvel = np.zeros((k, 2))
    trad = np.zeros(k)
    for j, t in enumerate(threats):
        tpos[j] = (t.x_m, t.y_m)
        tvel[j] = (t.vx_mps, t.vy_mps)
        trad[j] = t.radius_m
    speed = cfg.initial_speed_mps if m.speed_mps is None else m.speed_mps
    if not cfg.min_speed_mps <= speed <= cfg.max_speed_mps:
        raise UserError(f"scenario {m.name}: start.speed_mps {speed:g} lies outside the speed limits "
                        f"[{cfg.min_speed_mps:g}, {cfg.max_speed_mps:g}] m/s")
    if math.dist(m.start_xy_m, m.target_xy_m) <= cfg.arrival_radius_m:
        raise UserError(f"scenario {m.name}: the start lies within the arrival radius "
                        f"({cfg.arrival_radius_m:g} m) of the target")
    heading = physics.wrap_angle(math.radians(m.heading_deg))
    return (np.array(m.start_xy_m), speed, heading, np.array(m.target_xy_m), tpos, tvel, trad)
