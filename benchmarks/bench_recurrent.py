"""Decision time for one UAV of the recurrent (GRU) numpy policy beside the feed-forward one.

    python benchmarks/bench_recurrent.py [--algo ppo|hppo] [--policies FF GRU] [--decisions 3000] [--json OUT]

Without ``--policies`` it writes two untrained policy files of the default sizes (3 x 256 ReLU;
the GRU: ``low.recurrent=gru``, 128 wide) for paper-5 in a temporary folder: the weights do not
change the arithmetic's cost. With ``--policies`` it times the two given run folders or policy
files (feed-forward first). Each is called as ``evaluate`` calls it, ``TrainedPolicy`` on a batch
of one, on the observations of one real flight (the recurrent one's state reset at its start),
interleaved in rounds so both see the same load. Prints the median per decision in microseconds
and the GRU / feed-forward ratio.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def _untrained(algo: str, recurrent: str, folder: Path) -> Path:
    import warnings

    from hppo_uav.learners.ppo import PPOConfig
    from hppo_uav.learners.train import SuspectSettingWarning, TrainConfig, Trainer

    warnings.simplefilter("ignore", SuspectSettingWarning)  # an 8-step "run" that never trains

    cfg = TrainConfig(algo=algo, scenario="paper-5", num_envs=1, num_steps=8, total_steps=8,
                      low=PPOConfig(recurrent=recurrent))
    out = folder / f"{algo}-{recurrent}"
    Trainer(cfg, out).save_policy(out / "policy")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algo", default="ppo", choices=("ppo", "hppo"))
    parser.add_argument("--policies", nargs=2, default=None, metavar=("FEED_FORWARD", "GRU"))
    parser.add_argument("--decisions", type=int, default=3000)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()

    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.threads import limit_threads

    limit_threads(1)
    if args.policies:
        sources = [Path(p) for p in args.policies]
    else:
        tmp = Path(tempfile.mkdtemp(prefix="bench-recurrent-"))
        sources = [_untrained(args.algo, kind, tmp) for kind in ("none", "gru")]
    names = ["feed-forward", "GRU"]
    policies = [TrainedPolicy.load(s) for s in sources]
    assert not policies[0].recurrent and policies[1].recurrent, "give the feed-forward policy first, then the GRU"

    env = ManeuverEnv(policies[0].scenario or "paper-5", config=policies[0].world)
    obs, _ = env.reset(seed=0)
    observations = []
    while len(observations) < 600:  # the observations of one flight of the feed-forward policy
        observations.append(obs[None, :].astype(np.float64))
        obs, _, term, trunc, _ = env.step(policies[0](obs[None, :])[0])
        if term or trunc:
            break
    n = len(observations)
    timings: dict[str, list[float]] = {name: [] for name in names}
    for rnd in range(4):  # a warm-up round first, then interleaved rounds
        for name, policy in zip(names, policies, strict=True):
            for j in range(args.decisions // 3):
                if j % n == 0:
                    policy.reset()
                o = observations[j % n]
                t0 = time.perf_counter()
                policy(o)
                dt = time.perf_counter() - t0
                if rnd:
                    timings[name].append(dt)
    med = {name: statistics.median(v) * 1e6 for name, v in timings.items()}
    for name in names:
        print(f"{name:13s} {med[name]:7.1f} us per decision (median of {len(timings[name])}, batch 1, "
              f"{policies[1].algo})")
    print(f"GRU / feed-forward: {med['GRU'] / med['feed-forward']:.2f}x")
    if args.json:
        Path(args.json).write_text(json.dumps({"algo": policies[1].algo, "median_us": med,
                                               "sources": [str(s) for s in sources]}, indent=1) + "\n")


if __name__ == "__main__":
    main()
