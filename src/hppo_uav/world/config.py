"""Settings of the maneuvering world: kinematic limits, sensors, episode rules and reward.

Every field the paper gives carries the paper's value; every field the paper leaves open carries
the reading documented in ``docs/environment.md`` (SPEC section 6). The arena, start, target and
threats are not here: they belong to a scenario (``hppo_uav.world.scenario``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hppo_uav.errors import UserError
from hppo_uav.settings import coerce, coerce_fields

OBSERVATIONS = ("paper", "rich")
ANGLE_ENCODINGS = ("scaled", "sincos")
TRACKED_THREAT_FEATURES = 7
"""Entries per threat of the ``tracked_threats`` observation part."""
REWARD_MODES = ("paper", "aligned")

TERM_NAMES = ("approach", "safety", "motion", "threats", "outcome")
"""The reward terms of section 4.3 by name, in the order of the paper's weights epsilon_1..epsilon_5."""
TERM_SYMBOLS = {"approach": "R_app", "safety": "R_safe", "motion": "R_mot", "threats": "R_p", "outcome": "R_s"}
"""The paper's symbol of each term."""
FORMER_TERM_NAMES = {"app": "approach", "safe": "safety", "mot": "motion", "p": "threats", "s": "outcome"}
"""The names earlier versions gave the terms (runs and settings files they wrote still load)."""
PAPER_WEIGHTS = {"approach": 0.1, "safety": 0.2, "motion": 0.2, "threats": 0.3, "outcome": 0.2}
"""epsilon_1..epsilon_5 by term (paper section 5.2)."""


def reward_weights(value: Any, where: str = "reward.weights") -> dict[str, float]:
    """Term name -> weight, from a mapping by name (the paper's weights for the names it leaves out;
    the former short names accepted) or, as earlier versions wrote it, a list of five in term order."""
    if isinstance(value, (list, tuple)):
        if len(value) != len(TERM_NAMES):
            raise UserError(f"{where}: a list of weights must have {len(TERM_NAMES)} numbers "
                            f"({', '.join(TERM_NAMES)}), got {len(value)}")
        value = dict(zip(TERM_NAMES, value, strict=True))
    if not isinstance(value, dict):
        raise UserError(f"{where}: expected a mapping of term name to weight, got {value!r:.80}")
    out = dict(PAPER_WEIGHTS)
    for key, weight in value.items():
        name = FORMER_TERM_NAMES.get(key, key)
        if name not in out:
            raise UserError(f"{where}: unknown reward term {key!r} (known: {', '.join(TERM_NAMES)})")
        out[name] = coerce(weight, 0.0, f"{where}.{name}")
    return out


@dataclass(frozen=True)
class RewardConfig:
    """Low-level reward of paper section 4.3, the sum over the terms of weight[name] x term[name]:
    R = e1 R_app + e2 R_safe + e3 R_mot + e4 R_p + e5 R_s (TERM_NAMES, TERM_SYMBOLS)."""

    mode: str = "paper"
    """"paper": section 4.3 as printed (our readings below). "aligned": the same terms with three
    changes so that return tracks success (docs/environment.md): an avoided threat pays R_p only if
    it cut the straight line from the UAV to the target when it was engaged; a collision or exit
    forfeits every avoidance bonus of the episode; R_safe is continuous (no jump at first sight)."""
    weights: dict[str, float] = field(default_factory=lambda: dict(PAPER_WEIGHTS))
    """Term name -> weight (paper section 5.2: approach 0.1, safety 0.2, motion 0.2, threats 0.3,
    outcome 0.2). Given in part, the other terms keep the paper's weights; a list of five (the
    earlier format) is read in TERM_NAMES order."""
    avoid_bonus: float = 100.0
    """R_p for each threat avoided (counted once per threat per episode)."""
    collision_penalty: float = -50.0
    """R_p on entering a threat."""
    out_of_bounds_penalty: float = -50.0
    """R_p on leaving the arena (not in the paper; treated like entering a no-fly zone)."""
    arrival_bonus: float = 60.0
    """R_s on arrival at the target."""
    no_arrival_penalty: float = -5.0
    """R_s when the episode ends without arrival (the paper prints "5"; read as -5)."""
    time_penalty_per_s: float = 0.001
    """R_s at other times is -time_penalty_per_s * t, t the elapsed time in seconds."""
    timeout_forfeits: bool = False
    """A timeout takes back the avoidance bonuses of the episode's circle threats (R_p), as the
    aligned reward's collisions and exits do (a polygon zone's bonus is kept), so that a flight
    circling until time runs out is paid less than one that arrives. Off in both modes
    (docs/sensing.md: SAC with border rays, where timeouts were paid almost what arrivals were)."""
    motion_from_gain: bool = False
    """R_mot as the speed gained toward the target over the step, (d(t-1) - d(t)) / dt, instead of
    the paper's v cos(phi) at the step's end. The paper's term reads the heading after the step's
    turn, so a UAV that circles the target and turns toward it in every step is paid up to v per
    step while it gains nothing; the gain sums to the distance closed over a flight, so circling
    pays nothing. Off in both modes (docs/performance.md: the late fall of an aligned 10M run)."""
    avoid_engage_range_m: float = 50.0
    """The warning band of R_p: a threat is engaged once the UAV comes closer than this to its edge,
    and counts as avoided when the UAV leaves it beyond this distance, or arrives. Not given by the
    paper; 50 m is 3 s of flight at V_max. (At the full 200 m detection range most threats would pay
    merely for being flown past at a distance.)"""

    def __post_init__(self) -> None:
        object.__setattr__(self, "weights", reward_weights(self.weights))

    def weight_vector(self) -> tuple[float, ...]:
        """The weights in TERM_NAMES order (the kernels' parameter vector, recorded flights)."""
        return tuple(self.weights[name] for name in TERM_NAMES)


@dataclass(frozen=True)
class DisturbanceConfig:
    """Disturbances of the world and its sensors (docs/robustness.md), all off by default.

    Drawn per sub-env inside the batch kernels from a stream of their own (seeded with the env), so
    the scenario layouts of a seed are the same at every level. The simulator's own quantities
    (reward, R_safe, collisions) stay exact: noise is in what the agent observes, wind and delay in
    how it flies."""

    wind_mps: float = 0.0
    """Constant wind speed, m/s: it carries the UAV over ground (ground velocity = air velocity + wind)."""
    wind_direction_deg: float | None = None
    """Direction the wind blows towards, degrees counter-clockwise from world x; None: drawn
    uniformly per episode."""
    gust_std_mps: float = 0.0
    """Gusts on top of the constant wind: an Ornstein-Uhlenbeck process per axis with this
    stationary standard deviation, m/s."""
    gust_time_constant_s: float = 5.0
    """Correlation time of the gusts, s."""
    ray_noise_frac: float = 0.0
    """Gaussian range noise on each ray that sees a threat: standard deviation as a fraction of the
    true range (0.1: 10 %); the reading is clipped to [0, range]."""
    ray_dropout_prob: float = 0.0
    """Chance per ray and step that a reading is lost: it reads "nothing seen" (the full range)."""
    ray_quantum_m: float = 0.0
    """Quantisation step of the range readings, m (0: none); rounds to the nearest multiple."""
    position_noise_m: float = 0.0
    """Gaussian noise on the observed position, per axis, m (standard deviation). The target
    bearing and distance in the observation are computed from the noisy position."""
    heading_noise_deg: float = 0.0
    """Gaussian noise on the observed heading, degrees (standard deviation)."""
    action_delay_steps: int = 0
    """Actuation delay: the command applied in a step is the one given this many steps earlier
    (zero acceleration and turn until then)."""
    threat_speed_jitter_frac: float = 0.0
    """Moving threats' speed scaled by a factor drawn uniformly in [1 - f, 1 + f] per episode."""
    threat_heading_jitter_deg: float = 0.0
    """Moving threats' direction turned by an angle drawn uniformly in [-d, d] degrees per episode."""

    def __post_init__(self) -> None:
        checks = [
            ("wind_mps", self.wind_mps >= 0, "must be >= 0"),
            ("gust_std_mps", self.gust_std_mps >= 0, "must be >= 0"),
            ("gust_time_constant_s", self.gust_time_constant_s > 0, "must be > 0"),
            ("ray_noise_frac", self.ray_noise_frac >= 0, "must be >= 0"),
            ("ray_dropout_prob", 0 <= self.ray_dropout_prob <= 1, "must lie in [0, 1]"),
            ("ray_quantum_m", self.ray_quantum_m >= 0, "must be >= 0"),
            ("position_noise_m", self.position_noise_m >= 0, "must be >= 0"),
            ("heading_noise_deg", self.heading_noise_deg >= 0, "must be >= 0"),
            ("action_delay_steps", isinstance(self.action_delay_steps, int) and self.action_delay_steps >= 0,
             "must be an integer >= 0"),
            ("threat_speed_jitter_frac", 0 <= self.threat_speed_jitter_frac <= 1, "must lie in [0, 1]"),
            ("threat_heading_jitter_deg", 0 <= self.threat_heading_jitter_deg <= 180, "must lie in [0, 180]"),
        ]
        for name, ok, why in checks:
            if not ok:
                raise UserError(f"world config: disturbances.{name} {why} (got {getattr(self, name)!r})")

    @property
    def active(self) -> bool:
        """Whether any disturbance is on."""
        return self != DisturbanceConfig(gust_time_constant_s=self.gust_time_constant_s,
                                         wind_direction_deg=self.wind_direction_deg)

    @classmethod
    def from_dict(cls, values: Any, where: str = "world config: disturbances") -> DisturbanceConfig:
        if isinstance(values, DisturbanceConfig):
            return values
        if not isinstance(values, dict):
            raise UserError(f"{where}: expected a mapping of settings, got {values!r}")
        out = coerce_fields(cls, values, where)
        direction = out.get("wind_direction_deg")
        if direction is not None and not isinstance(direction, float):
            raise UserError(f"{where}.wind_direction_deg: expected a number or null, got {direction!r}")
        return cls(**out)


DISTURBANCES = tuple(f.name for f in dataclasses.fields(DisturbanceConfig)
                     if f.name not in ("wind_direction_deg", "gust_time_constant_s"))
"""The disturbance levels a robustness sweep can vary (``evaluate --sweep NAME=...``)."""


@dataclass(frozen=True)
class WorldConfig:
    """Physics, sensing and episode settings (paper Table 1 and section 2; gaps per SPEC 6)."""

    dt_s: float = 1.0
    """Integration step of eq. (4). Not given; 600 steps and 130-350 s flight times fit 1 s."""
    min_speed_mps: float = 5.0
    """V_min, the cruise speed (Table 1)."""
    max_speed_mps: float = 15.0
    """V_max (Table 1)."""
    max_accel_mps2: float = 10.0
    """a_max: |a| <= a_max (Table 1)."""
    max_turn_rate_rad_s: float = 0.5
    """omega_max: not given. 0.5 rad/s turns 90 degrees in about 3 s."""
    max_overload_g: float = 0.6
    """n_max: lateral acceleration v*omega <= n_max * g. Not given; 0.6 g caps the turn rate at
    0.39 rad/s at 15 m/s (turn radius 38 m), so a 200 m threat seen at 200 m can be flown around."""
    gravity_mps2: float = 9.81
    initial_speed_mps: float = 10.0
    """Speed at the start of every generated episode (fixed maps give their own)."""
    detection_range_m: float = 200.0
    """L, the detection radius (Table 1)."""
    n_rays: int = 6
    """Number of range rays (paper: six)."""
    fov_deg: float = 360.0
    """Field of view covered by the rays. 360: six rays 60 degrees apart around the UAV (default);
    a value below 360 spreads the rays evenly over a forward cone, edges included."""
    safety_margin_m: float = 10.0
    """d_safe: the keep-out condition is distance >= R + d_safe (section 2.3). Coming closer is a
    cost (Safety-Gymnasium style); entering R itself is a collision and ends the episode."""
    arrival_radius_m: float = 20.0
    """The episode is won when the flown segment comes within this distance of the target."""
    max_steps: int = 600
    """Episode length T (Table 2); reaching it truncates the episode."""
    observation: str = "paper"
    """"paper": the 14 numbers of section 4.1. "rich": adds per-ray threat velocities and the
    target distance (use with more rays, e.g. n_rays=16; the "rich" variant also turns on the
    three sensing options below)."""
    angles: str = "scaled"
    """How the heading and the target bearing are encoded: "scaled" (angle / pi, the paper's; it
    jumps from 1 to -1 at 180 degrees) or "sincos" (cosine and sine, two entries each, continuous)."""
    border_rays: bool = False
    """Rays also measure the arena border (a geofence the UAV knows): n_rays more entries, after the
    threat rays, each the range along that ray to the border over L (1: farther than L)."""
    ray_closing_speed: bool = False
    """n_rays more entries: per ray, how fast the UAV and the threat that ray hits close along the
    ray (relative velocity on the ray's direction, / V_max; positive when closing, 0 when none)."""
    tracked_threats: int = 0
    """k > 0: 7 k more entries at the end of the frame, a tracker's picture of the k nearest circular
    threats whose edge lies within the detection range (what the safety shield knows of the circles),
    nearest edge first: per threat the edge distance max(e, -L) / L, the cosine and sine of the
    centre's bearing from the heading, radius / (radius + L), the velocity forward and left / V_max,
    and 1 (an empty slot: all seven 0). 0: none (the paper)."""
    frame_stack: int = 1
    """Frames in the observation: the newest frame (the layout above) first, then the k - 1 before it,
    oldest last; at an episode start every slot holds the first frame. 1: no stacking (the paper)."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    """Wind, sensor noise, actuation delay, threat randomisation; all off by default."""

    def __post_init__(self) -> None:
        checks = [
            ("dt_s", self.dt_s > 0, "must be > 0"),
            ("min_speed_mps", self.min_speed_mps > 0, "must be > 0"),
            ("max_speed_mps", self.max_speed_mps >= self.min_speed_mps, "must be >= min_speed_mps"),
            ("max_accel_mps2", self.max_accel_mps2 >= 0, "must be >= 0"),
            ("max_turn_rate_rad_s", self.max_turn_rate_rad_s >= 0, "must be >= 0"),
            ("max_overload_g", self.max_overload_g > 0, "must be > 0"),
            ("gravity_mps2", self.gravity_mps2 > 0, "must be > 0"),
            (
                "initial_speed_mps",
                self.min_speed_mps <= self.initial_speed_mps <= self.max_speed_mps,
                "must lie within [min_speed_mps, max_speed_mps]",
            ),
            ("detection_range_m", self.detection_range_m > 0, "must be > 0"),
            ("n_rays", isinstance(self.n_rays, int) and self.n_rays >= 1, "must be an integer >= 1"),
            ("fov_deg", 0 < self.fov_deg <= 360, "must lie in (0, 360]"),
            ("safety_margin_m", self.safety_margin_m >= 0, "must be >= 0"),
            ("arrival_radius_m", self.arrival_radius_m > 0, "must be > 0"),
            ("max_steps", isinstance(self.max_steps, int) and self.max_steps >= 1, "must be an integer >= 1"),
            ("observation", self.observation in OBSERVATIONS, f"must be one of {', '.join(OBSERVATIONS)}"),
            ("angles", self.angles in ANGLE_ENCODINGS, f"must be one of {', '.join(ANGLE_ENCODINGS)}"),
            ("border_rays", isinstance(self.border_rays, bool), "must be true or false"),
            ("ray_closing_speed", isinstance(self.ray_closing_speed, bool), "must be true or false"),
            ("tracked_threats", isinstance(self.tracked_threats, int) and self.tracked_threats >= 0,
             "must be an integer >= 0"),
            ("frame_stack", isinstance(self.frame_stack, int) and self.frame_stack >= 1, "must be an integer >= 1"),
            ("reward.mode", self.reward.mode in REWARD_MODES, f"must be one of {', '.join(REWARD_MODES)}"),
            ("reward.avoid_engage_range_m", self.reward.avoid_engage_range_m > 0, "must be > 0"),
            ("reward.timeout_forfeits", isinstance(self.reward.timeout_forfeits, bool), "must be true or false"),
            ("reward.motion_from_gain", isinstance(self.reward.motion_from_gain, bool), "must be true or false"),
        ]
        for name, ok, why in checks:
            if not ok:
                raise UserError(f"world config: {name} {why} (got {_get(self, name)!r})")

    @property
    def ray_offsets_rad(self) -> np.ndarray:
        """Ray directions relative to the heading, counter-clockwise positive.

        Full circle: 0, 60, 120, 180, -120, -60 degrees for six rays (dead ahead first).
        Cone: evenly from -fov/2 to +fov/2, edges included.
        """
        n = self.n_rays
        if self.fov_deg >= 360.0:
            deg = 180.0 - (180.0 - np.arange(n) * 360.0 / n) % 360.0  # in (-180, 180]
        elif n == 1:
            deg = np.zeros(1)
        else:
            deg = np.linspace(-self.fov_deg / 2, self.fov_deg / 2, n)
        return np.deg2rad(deg)

    @property
    def front_ray_mask(self) -> np.ndarray:
        """Rays within 90 degrees of the heading: l_1..l_3 of R_safe for the paper's six rays."""
        return np.abs(self.ray_offsets_rad) <= math.pi / 2 + 1e-9

    def observation_layout(self) -> dict[str, slice]:
        """Where each part of the (newest) frame lies (written by ``physics._observe_one``), in order:
        ``own`` x, y, v, heading, t (``heading``: one entry, or cos and sin with angles="sincos";
        ``time``); ``rays``; ``border_rays`` (border_rays only); ``ray_velocities`` (rich only;
        forward, left per ray); ``ray_closing_speed`` (ray_closing_speed only); ``target`` xt, yt,
        bearing (``bearing``: one entry or cos and sin); ``target_distance`` (rich only);
        ``tracked_threats`` (``TRACKED_THREAT_FEATURES`` per tracked threat)."""
        n = self.n_rays
        na = 2 if self.angles == "sincos" else 1
        rich = self.observation == "rich"
        layout = {"own": slice(0, 4 + na), "heading": slice(3, 3 + na), "time": slice(3 + na, 4 + na)}
        j = 4 + na
        parts = [("rays", n, True), ("border_rays", n, self.border_rays), ("ray_velocities", 2 * n, rich),
                 ("ray_closing_speed", n, self.ray_closing_speed)]
        for name, size, on in parts:
            if on:
                layout[name] = slice(j, j + size)
                j += size
        layout["target"] = slice(j, j + 2 + na)
        layout["bearing"] = slice(j + 2, j + 2 + na)
        j += 2 + na
        if rich:
            layout["target_distance"] = slice(j, j + 1)
            j += 1
        if self.tracked_threats:
            layout["tracked_threats"] = slice(j, j + TRACKED_THREAT_FEATURES * self.tracked_threats)
        return layout

    def read_angle(self, obs: np.ndarray, part: str) -> np.ndarray:
        """The angle (rad) an observation batch (N, D) holds in ``part`` ("heading" or "bearing"),
        whichever its encoding."""
        cols = self.observation_layout()[part]
        if self.angles == "sincos":
            return np.arctan2(obs[:, cols.start + 1], obs[:, cols.start])
        return obs[:, cols.start] * math.pi

    def frame_size(self) -> int:
        """Entries of one frame (``observation_layout``)."""
        return max(part.stop for part in self.observation_layout().values())

    def observation_size(self) -> int:
        """Entries of the observation: ``frame_stack`` frames."""
        return self.frame_size() * self.frame_stack

    @classmethod
    def variant(cls, name: str, **overrides: Any) -> WorldConfig:
        """Named variants (``VARIANTS``): "paper" (the default); "rich" (16 rays that also see the
        border, threat velocities and closing speeds per ray, sin/cos angles, the target distance)."""
        if name not in VARIANTS:
            raise UserError(f"world config: unknown variant {name!r} (known: {', '.join(VARIANTS)})")
        base: dict[str, Any] = dict(VARIANTS[name])
        base.update(overrides)
        return cls.from_dict(base)

    @classmethod
    def from_dict(cls, values: dict[str, Any], where: str = "world") -> WorldConfig:
        """Build from plain values (keyword overrides, YAML, --set text such as "2e1"), each coerced
        to its field's type (``hppo_uav.settings``), naming any unknown or malformed field."""
        values = coerce_fields(cls, values, where, skip=("reward", "disturbances"))
        reward_values = values.pop("reward", {}) or {}
        if isinstance(reward_values, str):  # the shorthand reward: aligned
            reward_values = {"mode": reward_values}
        if isinstance(reward_values, RewardConfig):
            reward = reward_values
        else:
            reward = RewardConfig(**coerce_fields(RewardConfig, reward_values, f"{where}.reward", skip=("weights",)))
        disturbances = DisturbanceConfig.from_dict(values.pop("disturbances", None) or {}, f"{where}.disturbances")
        return cls(reward=reward, disturbances=disturbances, **values)


VARIANTS: dict[str, dict[str, Any]] = {
    "paper": {},
    "rich": {"observation": "rich", "n_rays": 16, "angles": "sincos", "border_rays": True, "ray_closing_speed": True},
}
"""The named variants of ``WorldConfig.variant``: the fields each sets. (The committed results'
"rich" rows set observation=rich and n_rays=16 only, the variant before the sensing options.)"""


def world_overrides(values: Any, where: str = "world") -> dict[str, Any]:
    """A run's ``world`` settings (WorldConfig fields, ``reward`` as a mapping, optional ``variant``)
    as plain values of the right types, checked by building the WorldConfig they describe."""
    if not isinstance(values, dict):
        raise UserError(f"{where}: expected a mapping, got {values!r}")
    values = dict(values)
    variant = values.pop("variant", None)
    if variant is not None and not isinstance(variant, str):
        raise UserError(f"{where}.variant: expected text, got {variant!r}")
    out = coerce_fields(WorldConfig, values, where, skip=("reward", "disturbances"))
    if "disturbances" in out:
        out["disturbances"] = coerce_fields(DisturbanceConfig, out["disturbances"] or {}, f"{where}.disturbances")
    if isinstance(out.get("reward"), str):  # the shorthand reward: aligned
        out["reward"] = {"mode": out["reward"]}
    if "reward" in out:
        out["reward"] = coerce_fields(RewardConfig, out["reward"] or {}, f"{where}.reward", skip=("weights",))
        if "weights" in out["reward"]:
            out["reward"]["weights"] = reward_weights(out["reward"]["weights"], f"{where}.reward.weights")
    WorldConfig.variant(variant or "paper", **out)
    return out if variant is None else {"variant": variant, **out}


def _get(cfg: WorldConfig, dotted: str) -> Any:
    obj: Any = cfg
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj
