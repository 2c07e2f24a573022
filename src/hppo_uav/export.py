"""Export a trained policy for use outside this package: ONNX graphs plus a contract.

``hppo-uav export POLICY --out DIR`` writes

* ``model.onnx`` (flat PPO and the SB3 baselines): raw observation (N, D) float32 -> action (N, 2)
  in [-1, 1]; the observation normaliser, the squash or clip of the action are inside the graph;
* ``high.onnx`` and ``low.onnx`` (H-PPO): one graph per level, the sub-goal state machine between
  them described in the contract (and written out in ``examples/fly_onnx.py``);
* a recurrent (GRU) policy's per-step graph also takes ``hidden`` and returns ``hidden_out``, its
  state from step to step (zeros at an episode start; docs/recurrent.md);
* ``contract.json``: units, frames, angle conventions, rays, the observation layout, the action's
  bounds and scaling, the control period, and for H-PPO the sub-goal rules.

The graphs are built with the ``onnx`` helper API from the very arrays the numpy controller
(:class:`hppo_uav.learners.policy.NumpyActor`) multiplies, so the two compute the same function;
``tests/test_export.py`` checks them against each other with onnxruntime. ``onnx`` is an optional
extra (``pip install hppo-uav[export]``): this module imports it only when a graph is built.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from hppo_uav.errors import UserError
from hppo_uav.learners.policy import NumpyActor, TrainedPolicy
from hppo_uav.learners.subgoals import SUBGOAL_FEATURES

CONTRACT_VERSION = 1
OPSET = 17
IR_VERSION = 8  # read by onnxruntime 1.10 and later


def _onnx():
    try:
        import onnx
    except ImportError:
        raise UserError("export needs the onnx package: pip install 'hppo-uav[export]'") from None
    return onnx


def actor_graph(actor: NumpyActor, squash: str, name: str):
    """The ONNX model of one level: observation -> normalise, clip to +-10 -> MLP -> first
    act_dim outputs -> tanh (squash "tanh") -> clip to [-1, 1]. A recurrent level also takes
    ``hidden`` (N, H) and returns ``hidden_out``: h' = GRU(x, hidden) (torch's GRUCell: gates r, z,
    n), the MLP reading [x, h']."""
    onnx = _onnx()
    from onnx import TensorProto, helper, numpy_helper

    inits: list = []
    nodes: list = []

    def const(key: str, value: np.ndarray) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value, np.float32), key))
        return key

    x = "observation"
    if actor.norm_obs:
        nodes.append(helper.make_node("Sub", [x, const("obs_mean", actor.mean)], ["obs_centred"]))
        nodes.append(helper.make_node("Div", ["obs_centred", const("obs_std", actor.std)], ["obs_scaled"]))
        nodes.append(helper.make_node("Clip", ["obs_scaled", const("clip_lo10", -10.0), const("clip_hi10", 10.0)],
                                      ["obs_normalised"]))
        x = "obs_normalised"
    inputs = [helper.make_tensor_value_info("observation", TensorProto.FLOAT, ["batch", actor.obs_dim])]
    outputs = [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", actor.act_dim])]
    m = actor.memory_size
    if m:
        inputs.append(helper.make_tensor_value_info("hidden", TensorProto.FLOAT, ["batch", m]))
        outputs.append(helper.make_tensor_value_info("hidden_out", TensorProto.FLOAT, ["batch", m]))
        inits.append(numpy_helper.from_array(np.asarray([2 * m, m], np.int64), "gate_split"))
        inits.append(numpy_helper.from_array(np.asarray([m, m], np.int64), "rz_split"))
        for part, src, w, b in (("i", x, actor.w_ih, actor.b_ih), ("h", "hidden", actor.w_hh, actor.b_hh)):
            nodes.append(helper.make_node("MatMul", [src, const(f"gru_w_{part}", w)], [f"gru_mm_{part}"]))
            nodes.append(helper.make_node("Add", [f"gru_mm_{part}", const(f"gru_b_{part}", b)], [f"gru_g{part}"]))
            nodes.append(helper.make_node("Split", [f"gru_g{part}", "gate_split"], [f"gru_rz_{part}", f"gru_n_{part}"],
                                          axis=1))
        nodes.append(helper.make_node("Add", ["gru_rz_i", "gru_rz_h"], ["gru_rz_sum"]))
        nodes.append(helper.make_node("Sigmoid", ["gru_rz_sum"], ["gru_rz"]))
        nodes.append(helper.make_node("Split", ["gru_rz", "rz_split"], ["gru_r", "gru_z"], axis=1))
        nodes.append(helper.make_node("Mul", ["gru_r", "gru_n_h"], ["gru_rn"]))
        nodes.append(helper.make_node("Add", ["gru_n_i", "gru_rn"], ["gru_n_sum"]))
        nodes.append(helper.make_node("Tanh", ["gru_n_sum"], ["gru_n"]))
        nodes.append(helper.make_node("Sub", ["hidden", "gru_n"], ["gru_dh"]))  # h' = n + z (h - n)
        nodes.append(helper.make_node("Mul", ["gru_z", "gru_dh"], ["gru_zdh"]))
        nodes.append(helper.make_node("Add", ["gru_n", "gru_zdh"], ["hidden_out"]))
        nodes.append(helper.make_node("Concat", [x, "hidden_out"], ["features"], axis=1))
        x = "features"
    last = len(actor.layers) - 1
    for j, (w, b) in enumerate(actor.layers):
        nodes.append(helper.make_node("MatMul", [x, const(f"w{j}", w)], [f"mm{j}"]))
        nodes.append(helper.make_node("Add", [f"mm{j}", const(f"b{j}", b)], [f"h{j}"]))
        x = f"h{j}"
        if j < last:
            nodes.append(helper.make_node("Relu" if actor.relu else "Tanh", [x], [f"a{j}"]))
            x = f"a{j}"
    if actor.layers[-1][1].shape[0] != actor.act_dim:
        for key, value in (("slice_start", [0]), ("slice_end", [actor.act_dim]), ("slice_axis", [1])):
            inits.append(numpy_helper.from_array(np.asarray(value, np.int64), key))
        nodes.append(helper.make_node("Slice", [x, "slice_start", "slice_end", "slice_axis"], ["mean_action"]))
        x = "mean_action"
    if squash == "tanh":
        nodes.append(helper.make_node("Tanh", [x], ["squashed"]))
        x = "squashed"
    nodes.append(helper.make_node("Clip", [x, const("clip_lo1", -1.0), const("clip_hi1", 1.0)], ["action"]))
    graph = helper.make_graph(nodes, name, inputs, outputs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="hppo-uav")
    model.ir_version = IR_VERSION
    onnx.checker.check_model(model)
    return model


def _observation_entries(policy: TrainedPolicy) -> list[dict[str, Any]]:
    """One record per observation entry: its index, name, formula and unit before scaling."""
    w = policy.world
    length_m, width_m = policy.meta["arena_m"][:2]
    layout = w.observation_layout()
    offsets = np.degrees(w.ray_offsets_rad)
    sincos = w.angles == "sincos"

    def angle(name: str, formula: str) -> list[dict[str, Any]]:
        if sincos:
            return [{"name": f"{name}_cos", "formula": f"cos({formula})", "unit": "1"},
                    {"name": f"{name}_sin", "formula": f"sin({formula})", "unit": "1"}]
        return [{"name": name, "formula": f"{formula} / pi", "unit": "rad"}]

    rows: list[dict[str, Any]] = [
        {"name": "x", "formula": f"x_m / {length_m}", "unit": "m"},
        {"name": "y", "formula": f"y_m / {width_m}", "unit": "m"},
        {"name": "speed", "formula": f"speed_mps / {w.max_speed_mps}", "unit": "m/s"},
        *angle("heading", "heading_rad"),
        {"name": "time", "formula": f"step / {w.max_steps}", "unit": "control steps since the episode start"},
    ]
    for r in range(w.n_rays):
        rows.append({"name": f"ray_{r}", "formula": f"min(range_m, {w.detection_range_m}) / {w.detection_range_m}",
                     "unit": "m", "ray_offset_deg": float(offsets[r])})
    if "border_rays" in layout:
        for r in range(w.n_rays):
            rows.append({"name": f"ray_{r}_border", "unit": "m", "ray_offset_deg": float(offsets[r]),
                         "formula": f"min(border_range_m, {w.detection_range_m}) / {w.detection_range_m}",
                         "note": f"range along the ray to the arena border [0, {length_m}] x [0, {width_m}]; "
                                 "0 outside it"})
    if "ray_velocities" in layout:
        for r in range(w.n_rays):
            for part in ("forward", "left"):
                rows.append({"name": f"ray_{r}_threat_velocity_{part}",
                             "formula": f"v_{part}_mps / {w.max_speed_mps}", "unit": "m/s",
                             "note": "velocity of the threat this ray hit, in the UAV's body frame; 0 when none"})
    if "ray_closing_speed" in layout:
        for r in range(w.n_rays):
            rows.append({"name": f"ray_{r}_closing_speed", "formula": f"closing_mps / {w.max_speed_mps}",
                         "unit": "m/s", "note": "(UAV velocity - velocity of the threat this ray hit) along the "
                                                "ray's direction; positive when closing, 0 when none"})
    rows += [
        {"name": "target_x", "formula": f"target_x_m / {length_m}", "unit": "m"},
        {"name": "target_y", "formula": f"target_y_m / {width_m}", "unit": "m"},
        *angle("target_bearing", "wrap(atan2(target_y_m - y_m, target_x_m - x_m) - heading_rad)"),
    ]
    if "target_distance" in layout:
        diag = math.hypot(length_m, width_m)
        rows.append({"name": "target_distance", "formula": f"hypot(target_x_m - x_m, target_y_m - y_m) / {diag}",
                     "unit": "m"})
    for t in range(w.tracked_threats):
        note = (f"tracked threat {t}: the circular threats whose edge lies within {w.detection_range_m} m, "
                f"ordered by edge distance, nearest first (0); all seven entries 0 when fewer are tracked")
        rows += [
            {"name": f"threat_{t}_edge", "formula": f"max(edge_m, -{w.detection_range_m}) / {w.detection_range_m}",
             "unit": "m", "note": note},
            {"name": f"threat_{t}_bearing_cos", "formula": "cos(bearing of the centre from the heading)", "unit": "1"},
            {"name": f"threat_{t}_bearing_sin", "formula": "sin(bearing of the centre from the heading)", "unit": "1"},
            {"name": f"threat_{t}_radius", "formula": f"radius_m / (radius_m + {w.detection_range_m})", "unit": "m"},
            {"name": f"threat_{t}_velocity_forward", "formula": f"v_forward_mps / {w.max_speed_mps}", "unit": "m/s"},
            {"name": f"threat_{t}_velocity_left", "formula": f"v_left_mps / {w.max_speed_mps}", "unit": "m/s"},
            {"name": f"threat_{t}_present", "formula": "1 for a tracked threat, 0 for an empty slot", "unit": "1"},
        ]
    assert len(rows) == w.frame_size()
    frame = list(rows)
    for back in range(1, w.frame_stack):  # frame stacking: the earlier frames after the newest
        rows += [{**row, "name": f"{row['name']}@-{back}",
                  "frame": f"{back} steps earlier (at an episode start: the first frame)"} for row in frame]
    for j, row in enumerate(rows):
        row["index"] = j
    assert len(rows) == w.observation_size()
    return rows


def contract(policy: TrainedPolicy, graphs: dict[str, str]) -> dict[str, Any]:
    """What an integrator needs to feed the graphs and read their outputs (docs/export.md)."""
    w = policy.world
    length_m, width_m = policy.meta["arena_m"][:2]
    out: dict[str, Any] = {
        "contract_version": CONTRACT_VERSION,
        "algo": policy.algo,
        "kind": "hierarchical" if policy.hier else "flat",
        "graphs": {name: {"file": file, "input": "observation", "output": "action", "dtype": "float32"}
                   for name, file in graphs.items()},
        "recurrent": None,
        "control_period_s": w.dt_s,
        "units": {"length": "m", "speed": "m/s", "angle": "rad", "time": "s"},
        "frames": {
            "world": f"x along the arena's length [0, {length_m}] m, y along its width [0, {width_m}] m, "
                     "origin at a corner, z up (counter-clockwise angles)",
            "body": "forward along the heading, left 90 degrees counter-clockwise of it",
        },
        "angles": "radians, counter-clockwise from the world x axis, wrapped to (-pi, pi]; wrap(a) maps any angle "
                  "into that interval",
        "arena_m": [length_m, width_m],
        "rays": {
            "count": w.n_rays, "fov_deg": w.fov_deg, "max_range_m": w.detection_range_m,
            "offsets_deg": [float(d) for d in np.degrees(w.ray_offsets_rad)],
            "order": "as offsets_deg, each relative to the heading, counter-clockwise positive",
            "nothing_seen": f"a ray that sees nothing within range reads the full range ({w.detection_range_m} m, "
                            "1.0 scaled); a ray starting inside a threat reads 0",
        },
        "observation": {
            "size": w.observation_size(), "dtype": "float32",
            "max_speed_mps": w.max_speed_mps, "max_steps": w.max_steps,
            "normalisation": "the graphs take the observation exactly as listed (each entry its formula); the "
                             "running mean/std normaliser of training (x - mean) / sqrt(var + 1e-8), clipped to "
                             "[-10, 10], is inside the graph",
            "entries": _observation_entries(policy),
        },
        "action": {
            "size": 2, "bounds": [-1.0, 1.0],
            "entries": [
                {"index": 0, "name": "acceleration", "scaling": f"a_mps2 = action[0] * {w.max_accel_mps2}"},
                {"index": 1, "name": "turn_rate", "scaling": f"omega_rad_s = action[1] * {w.max_turn_rate_rad_s}, "
                 f"then |omega| <= {w.max_overload_g} * {w.gravity_mps2} / speed_mps (overload limit)"},
            ],
            "max_accel_mps2": w.max_accel_mps2, "max_turn_rate_rad_s": w.max_turn_rate_rad_s,
            "max_lateral_accel_mps2": w.max_overload_g * w.gravity_mps2,
            "speed_limits_mps": [w.min_speed_mps, w.max_speed_mps],
            "kinematics": "over one control period dt: position += speed * dt * (cos heading, sin heading), "
                          "then speed = clip(speed + a dt, v_min, v_max), heading = wrap(heading + omega dt)",
        },
    }
    if policy.recurrent:
        graph = "low" if policy.hier else "policy"
        out["graphs"][graph].update(state_input="hidden", state_output="hidden_out")
        out["recurrent"] = {
            "graph": graph, "kind": "gru", "state_size": policy.low.memory_size,
            "state": f"hidden (1, {policy.low.memory_size}) float32: zeros at an episode start; feed it with each "
                     "observation and keep the graph's hidden_out for the next step",
        }
    if w.disturbances.active:
        out["trained_under_disturbances"] = dataclasses.asdict(w.disturbances)
    if policy.hier:
        sg = policy.subgoals
        out["subgoals"] = {
            "interval_steps": sg.interval, "reach_radius_m": sg.reach_radius_m,
            "min_range_m": sg.min_range_m, "max_range_m": sg.max_range_m, "max_angle_deg": sg.max_angle_deg,
            "cap_at_target": sg.cap_at_target, "edge_margin_m": sg.edge_margin_m,
            "positions": "the state machine reads the UAV's position, heading and the target back from the "
                         "float32 observation (x = obs[0] * arena length, heading = obs[3] * pi, or "
                         "atan2(obs[4], obs[3]) with sin/cos angles, ...), as in training",
            "state": "goal_xy_m (world frame) and k, the steps flown towards it; at an episode start k = "
                     "interval_steps, so the first step chooses",
            "when_to_choose": "before a step, when k >= interval_steps or the UAV lies within reach_radius_m of the "
                              "goal: run the high graph on the observation, set the goal from its action, k = 0",
            "goal_from_high_action": "u = clip(high action, -1, 1); bearing = atan2(target - position); angle = "
                                     "bearing + u[0] * max_angle_deg; dist = min_range_m + (u[1] + 1) / 2 * "
                                     "(max_range_m - min_range_m), capped at the target's distance when "
                                     "cap_at_target; goal = position + dist (cos angle, sin angle), then clipped "
                                     "per axis to [min(m, target), max(side - m, target)] with m = min(edge_margin_m, "
                                     "side / 2)",
            "low_observation": f"the observation followed by {SUBGOAL_FEATURES} numbers: the goal's forward and left "
                               "offsets in the body frame / max_range_m, its distance / max_range_m, and "
                               "1 - k / interval_steps; after the low graph runs, k += 1",
        }
    return out


def export_policy(source: str | Path, out: str | Path) -> list[Path]:
    """Write the graphs and contract.json of the policy at ``source`` into folder ``out``."""
    onnx = _onnx()
    policy = TrainedPolicy.load(source)
    models = {}
    if policy.hier:
        models["high"] = ("high.onnx", actor_graph(policy.high, "clip", "hppo_high"))
        models["low"] = ("low.onnx", actor_graph(policy.low, "clip", "hppo_low"))
    else:
        models["policy"] = ("model.onnx", actor_graph(policy.low, "tanh" if policy.tanh else "clip", policy.algo))
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise UserError(f"--out {folder}: exists and is not a folder")
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for file, model in models.values():
        onnx.save(model, str(folder / file))
        written.append(folder / file)
    doc = contract(policy, {name: file for name, (file, _) in models.items()})
    (folder / "contract.json").write_text(json.dumps(doc, indent=1) + "\n")
    written.append(folder / "contract.json")
    return written
