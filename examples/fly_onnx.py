"""Fly a policy exported by ``hppo-uav export`` with onnxruntime and numpy only.

    python examples/fly_onnx.py EXPORT_DIR STATES.json [--out ACTIONS.json]

``STATES.json`` is a list of measured states, one per control period (contract.json's
``control_period_s``), each a dict:

    {"episode_start": true | false,            # true on the first state of a flight
     "x_m": .., "y_m": .., "speed_mps": .., "heading_rad": ..,   # world frame, see the contract
     "step": ..,                                # control periods since the flight began
     "target_x_m": .., "target_y_m": ..,
     "ray_ranges_m": [..],                      # in the contract's ray order; > max range: nothing seen
     "ray_threat_velocity_mps": [[fwd, left], ..],   # only for a "rich" observation
     "ray_closing_speed_mps": [..],             # only with ray_closing_speed
     "tracked_threats": [{"x_m": .., "y_m": .., "radius_m": .., "vx_mps": .., "vy_mps": ..}, ..]}
                                                # only with tracked_threats: the tracker's circular
                                                # threats, world frame, any order (those beyond range
                                                # are left out here)

and the output is one {"action": [u_accel, u_turn], "accel_mps2": .., "turn_rate_rad_s": ..} per
state. For an autopilot, ``OnnxController(EXPORT_DIR).decide(state)`` is the one call per period.
Nothing here imports torch or hppo_uav: it reads contract.json and the graphs only.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import onnxruntime as ort


def border_range(x: float, y: float, ux: float, uy: float, length: float, width: float, cap: float) -> float:
    """Range along the unit ray (x, y) + t (ux, uy) to the edge of [0, length] x [0, width], at most
    cap; 0 outside it."""
    if not (0.0 <= x <= length and 0.0 <= y <= width):
        return 0.0
    t = cap
    if ux != 0.0:
        t = min(t, ((length if ux > 0 else 0.0) - x) / ux)
    if uy != 0.0:
        t = min(t, ((width if uy > 0 else 0.0) - y) / uy)
    return t


def wrap(angle: float) -> float:
    """Angle in (-pi, pi]."""
    a = math.remainder(angle, 2.0 * math.pi)
    return math.pi if a == -math.pi else a


class OnnxController:
    """The exported policy as a controller of one UAV: measured state -> command."""

    def __init__(self, export_dir: str | Path) -> None:
        folder = Path(export_dir)
        self.contract = c = json.loads((folder / "contract.json").read_text())
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        self.sessions = {name: ort.InferenceSession(str(folder / g["file"]), options,
                                                    providers=["CPUExecutionProvider"])
                         for name, g in c["graphs"].items()}
        self.length_m, self.width_m = c["arena_m"]
        # A stacked observation (frame_stack) holds the newest frame first, then earlier ones ("name@-1", ...).
        self.entries = [e["name"] for e in c["observation"]["entries"] if "@" not in e["name"]]
        self.at = {name: j for j, name in enumerate(self.entries)}
        self.frame_size = len(self.entries)
        self.n_rays = c["rays"]["count"]
        self.range_m = c["rays"]["max_range_m"]
        self.offsets = np.radians(np.asarray(c["rays"]["offsets_deg"], np.float64))
        self.sincos = "heading_cos" in self.at
        self.n_tracked = sum(1 for name in self.entries if name.endswith("_present"))  # tracked-threat slots
        self.obs = np.zeros((1, c["observation"]["size"]), np.float32)
        self.max_speed = c["observation"]["max_speed_mps"]
        self.max_steps = c["observation"]["max_steps"]
        self.sub = c.get("subgoals")
        self.low_obs = np.zeros((1, self.obs.shape[1] + 4), np.float32)
        self.rec = c.get("recurrent")  # a GRU policy: its graph carries a hidden state from step to step
        self.reset()

    def reset(self) -> None:
        """A new flight: H-PPO chooses a new sub-goal on the next decision."""
        self.goal = (0.0, 0.0)
        self.k = self.sub["interval_steps"] if self.sub else 0
        self.k_frames = 0
        self.hidden = np.zeros((1, self.rec["state_size"]), np.float32) if self.rec else None

    def observation(self, s: dict) -> np.ndarray:
        """The contract's observation vector of a measured state: a (1, D) float32 buffer, reused.
        Each entry is computed by its name in the contract (docs/export.md lists them)."""
        x, y, b = s["x_m"], s["y_m"], s["heading_rad"]
        tx, ty = s["target_x_m"], s["target_y_m"]
        n, rng = self.n_rays, self.range_m
        phi = wrap(math.atan2(ty - y, tx - x) - b)
        v = {"x": x / self.length_m, "y": y / self.width_m, "speed": s["speed_mps"] / self.max_speed,
             "heading": b / math.pi, "heading_cos": math.cos(b), "heading_sin": math.sin(b),
             "time": s["step"] / self.max_steps, "target_x": tx / self.length_m, "target_y": ty / self.width_m,
             "target_bearing": phi / math.pi, "target_bearing_cos": math.cos(phi),
             "target_bearing_sin": math.sin(phi),
             "target_distance": math.hypot(tx - x, ty - y) / math.hypot(self.length_m, self.width_m)}
        rays = np.minimum(np.asarray(s["ray_ranges_m"], np.float64), rng) / rng
        v.update({f"ray_{r}": rays[r] for r in range(n)})
        if "ray_0_border" in self.at:  # the geofence: the range along each ray to the arena's edge
            for r in range(n):
                ux, uy = math.cos(b + self.offsets[r]), math.sin(b + self.offsets[r])
                v[f"ray_{r}_border"] = border_range(x, y, ux, uy, self.length_m, self.width_m, rng) / rng
        if "ray_0_threat_velocity_forward" in self.at:
            vel = np.asarray(s["ray_threat_velocity_mps"], np.float64).reshape(-1, 2) / self.max_speed
            for r in range(n):
                v[f"ray_{r}_threat_velocity_forward"], v[f"ray_{r}_threat_velocity_left"] = vel[r]
        if "ray_0_closing_speed" in self.at:
            closing = np.asarray(s["ray_closing_speed_mps"], np.float64) / self.max_speed
            v.update({f"ray_{r}_closing_speed": closing[r] for r in range(n)})
        if "threat_0_edge" in self.at:
            v.update(self._tracked(s["tracked_threats"], x, y, b))
        frame = np.array([v[name] for name in self.entries], np.float32)
        d = self.frame_size
        if s.get("episode_start") or self.k_frames == 0:  # every slot holds the first frame
            self.obs[0] = np.tile(frame, self.obs.shape[1] // d)
        else:
            self.obs[0, d:] = self.obs[0, :-d].copy()
            self.obs[0, :d] = frame
        self.k_frames += 1
        return self.obs

    def _tracked(self, threats: list[dict], x: float, y: float, b: float) -> dict[str, float]:
        """The tracked-threat entries: the nearest edges first among those within range, empty slots 0."""
        rng, c, s = self.range_m, math.cos(b), math.sin(b)
        near = []
        for t in threats:
            dx, dy = t["x_m"] - x, t["y_m"] - y
            edge = math.hypot(dx, dy) - t["radius_m"]
            if t["radius_m"] > 0 and edge < rng:
                near.append((edge, dx, dy, t))
        near.sort(key=lambda item: item[0])
        out = {}
        for k in range(self.n_tracked):
            names = [f"threat_{k}_{f}" for f in ("edge", "bearing_cos", "bearing_sin", "radius", "velocity_forward",
                                                  "velocity_left", "present")]
            if k >= len(near):
                out.update(dict.fromkeys(names, 0.0))
                continue
            edge, dx, dy, t = near[k]
            d = math.hypot(dx, dy)
            vx, vy = t["vx_mps"], t["vy_mps"]
            values = (max(edge, -rng) / rng, (dx * c + dy * s) / d if d > 0 else 1.0,
                      (-dx * s + dy * c) / d if d > 0 else 0.0, t["radius_m"] / (t["radius_m"] + rng),
                      (vx * c + vy * s) / self.max_speed, (-vx * s + vy * c) / self.max_speed, 1.0)
            out.update(zip(names, values, strict=True))
        return out

    def _from_observation(self, obs: np.ndarray) -> tuple[float, float, float, float, float]:
        """(x, y, heading, target x, target y) as the graphs see them: read back from the float32
        observation, so the sub-goal follows exactly what the policy was trained on."""
        o, at = obs[0], self.at
        if self.sincos:
            heading = math.atan2(float(o[at["heading_sin"]]), float(o[at["heading_cos"]]))
        else:
            heading = float(o[at["heading"]]) * math.pi
        return (float(o[at["x"]]) * self.length_m, float(o[at["y"]]) * self.width_m, heading,
                float(o[at["target_x"]]) * self.length_m, float(o[at["target_y"]]) * self.width_m)

    def _run(self, name: str, obs: np.ndarray) -> np.ndarray:
        if self.rec and name == self.rec["graph"]:
            action, self.hidden = self.sessions[name].run(None, {"observation": obs, "hidden": self.hidden})
            return action[0]
        return self.sessions[name].run(None, {"observation": obs})[0][0]

    def _choose_goal(self, obs: np.ndarray) -> None:
        sub = self.sub
        u = np.clip(self._run("high", obs).astype(np.float64), -1.0, 1.0)
        x, y, _, tx, ty = self._from_observation(obs)
        bearing = math.atan2(ty - y, tx - x)
        angle = bearing + u[0] * math.radians(sub["max_angle_deg"])
        dist = sub["min_range_m"] + 0.5 * (u[1] + 1.0) * (sub["max_range_m"] - sub["min_range_m"])
        if sub["cap_at_target"]:
            dist = min(dist, math.hypot(tx - x, ty - y))
        gx, gy = x + dist * math.cos(angle), y + dist * math.sin(angle)
        m = min(sub["edge_margin_m"], 0.5 * self.length_m, 0.5 * self.width_m)
        self.goal = (min(max(gx, min(m, tx)), max(self.length_m - m, tx)),
                     min(max(gy, min(m, ty)), max(self.width_m - m, ty)))
        self.k = 0

    def decide(self, state: dict) -> dict:
        """One control period: the measured state in, the command out."""
        if state.get("episode_start"):
            self.reset()
        obs = self.observation(state)
        if self.sub is None:
            u = self._run("policy", obs)
        else:
            # The contract's state machine: a new sub-goal when the interval is over or the goal reached.
            sub = self.sub
            x, y, b, _, _ = self._from_observation(obs)
            gx, gy = self.goal
            if self.k >= sub["interval_steps"] or math.hypot(gx - x, gy - y) <= sub["reach_radius_m"]:
                self._choose_goal(obs)
                gx, gy = self.goal
            dx, dy = gx - x, gy - y
            r = sub["max_range_m"]
            c, sn = math.cos(b), math.sin(b)
            low = self.low_obs
            low[0, :-4] = obs[0]
            low[0, -4:] = ((c * dx + sn * dy) / r, (-sn * dx + c * dy) / r, math.hypot(dx, dy) / r,
                           1.0 - self.k / sub["interval_steps"])
            u = self._run("low", low)
            self.k += 1
        u = np.clip(u.astype(np.float64), -1.0, 1.0)
        return {"action": [float(u[0]), float(u[1])], **self.command(u, state["speed_mps"])}

    def command(self, u: np.ndarray, speed_mps: float) -> dict:
        """The action scaled to physical units as the contract's action entries say."""
        act = self.contract["action"]
        w_lim = act["max_lateral_accel_mps2"] / max(speed_mps, 1e-9)
        w = min(w_lim, max(-w_lim, u[1] * act["max_turn_rate_rad_s"]))
        return {"accel_mps2": float(u[0] * act["max_accel_mps2"]), "turn_rate_rad_s": float(w)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("export_dir")
    parser.add_argument("states", help="JSON list of measured states")
    parser.add_argument("--out", default=None, help="write the commands as JSON here (default: print)")
    args = parser.parse_args()
    controller = OnnxController(args.export_dir)
    states = json.loads(Path(args.states).read_text())
    commands = [controller.decide(s) for s in states]
    text = json.dumps(commands)
    if args.out:
        Path(args.out).write_text(text)
    else:
        print(text)


if __name__ == "__main__":
    main()
