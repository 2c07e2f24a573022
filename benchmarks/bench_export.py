"""Decision time for one UAV: the exported ONNX graphs in onnxruntime beside the numpy controller.

    python benchmarks/bench_export.py [--policy paper-5] [--decisions 2000] [--json OUT.json]

Exports the policy to a temporary folder, then times, interleaved in one run (the machine's speed
varies), one decision at a time on the observations of a real flight:

- ``numpy controller``: ``TrainedPolicy`` called on a batch of one (what ``evaluate`` flies);
- ``onnxruntime controller``: ``examples/fly_onnx.py``'s ``OnnxController.decide`` on the same
  flight's measured states (observation assembly, sub-goal state machine and scaling included);
- ``onnxruntime graph``: one ``InferenceSession.run`` of the per-step graph (H-PPO: the low level)
  on a batch of one, single-threaded.

Prints medians in microseconds and the onnxruntime / numpy ratio.
"""

from __future__ import annotations

import argparse
import json
import runpy
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", default="paper-5", help="shipped name, run folder or policy file")
    parser.add_argument("--decisions", type=int, default=2000)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()

    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.export import export_policy
    from hppo_uav.learners import policy_path
    from hppo_uav.learners.policy import TrainedPolicy

    source = policy_path(args.policy)
    policy = TrainedPolicy.load(source)
    folder = Path(tempfile.mkdtemp(prefix="bench-export-"))
    export_policy(source, folder)
    fly_onnx = runpy.run_path(str(ROOT / "examples" / "fly_onnx.py"))
    onnx_ctl = fly_onnx["OnnxController"](folder)

    # One flight's observations and measured states (repeated to the number of decisions).
    env = ManeuverEnv(policy.scenario or "paper-5", config=policy.world)
    lay = env.config.observation_layout()
    obs, _ = env.reset(seed=0)
    policy.reset()
    observations, states = [], []
    while len(observations) < 600:
        b = env.batch
        s = {"episode_start": not observations, "x_m": float(b.pos[0, 0]), "y_m": float(b.pos[0, 1]),
             "speed_mps": float(b.speed[0]), "heading_rad": float(b.heading[0]), "step": int(b.steps[0]),
             "target_x_m": float(b.target[0, 0]), "target_y_m": float(b.target[0, 1]),
             "ray_ranges_m": (obs[lay["rays"]] * env.config.detection_range_m).tolist()}
        if "ray_velocities" in lay:
            s["ray_threat_velocity_mps"] = (obs[lay["ray_velocities"]] * env.config.max_speed_mps).reshape(-1, 2)
        observations.append(obs[None, :].astype(np.float64))
        states.append(s)
        obs, _, term, trunc, _ = env.step(policy(obs[None, :])[0])
        if term or trunc:
            break
    graph = onnx_ctl.sessions["low" if policy.hier else "policy"]
    width = graph.get_inputs()[0].shape[1]
    graph_in = {"observation": np.zeros((1, width), np.float32)}

    timings: dict[str, list[float]] = {"numpy controller": [], "onnxruntime controller": [], "onnxruntime graph": []}
    n = len(observations)
    for rep in range(3):  # warm-up pass first, then interleaved rounds
        for j in range(args.decisions):
            o, s = observations[j % n], states[j % n]
            if j % n == 0:
                policy.reset()
                onnx_ctl.reset()
            t0 = time.perf_counter()
            policy(o)
            t1 = time.perf_counter()
            onnx_ctl.decide(s)
            t2 = time.perf_counter()
            graph.run(None, graph_in)
            t3 = time.perf_counter()
            if rep:
                timings["numpy controller"].append(t1 - t0)
                timings["onnxruntime controller"].append(t2 - t1)
                timings["onnxruntime graph"].append(t3 - t2)
    medians = {k: 1e6 * statistics.median(v) for k, v in timings.items()}
    import onnxruntime

    print(f"{policy.describe()}; onnxruntime {onnxruntime.__version__}; {2 * args.decisions} decisions each, batch 1")
    for k, us in medians.items():
        print(f"  {k:24s} median {us:7.1f} µs")
    ratio = medians["onnxruntime controller"] / medians["numpy controller"]
    print(f"  onnxruntime controller / numpy controller: {ratio:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"policy": str(args.policy), "median_us": medians, "ratio": ratio,
                                               "python": sys.version.split()[0]}, indent=1))


if __name__ == "__main__":
    main()
