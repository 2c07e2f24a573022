"""Does a trained GRU policy use its memory? Its success with the state carried against zeroed.

    python benchmarks/recurrent_memory_use.py RUN [RUN ...] [--episodes 500] [--split validation]

Each run (a GRU policy) flies the same scenarios twice, as ``evaluate`` flies them (episode j
from the split's seed base + j): once as trained, the hidden state carried from step to step, and
once with the state zeroed before every decision, so each step sees the present observation only.
A policy that gains nothing from its memory flies the same in both.
"""

from __future__ import annotations

import argparse


class Amnesic:
    """A recurrent policy whose hidden state is zeroed before every decision."""

    def __init__(self, policy) -> None:
        self.policy = policy

    def reset(self) -> None:
        self.policy.reset()

    def __call__(self, obs):
        self.policy.reset()
        return self.policy(obs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--split", default="validation", choices=("test", "validation"))
    args = parser.parse_args()

    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import SEED_BASES, evaluate
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.threads import limit_threads

    limit_threads(1)
    for run in args.runs:
        policy = TrainedPolicy.load(run)
        if not policy.recurrent:
            raise SystemExit(f"{run}: not a recurrent policy")
        env = ManeuverEnv(policy.scenario or "paper-5", config=policy.world)
        for name, ctl in (("state carried", policy), ("state zeroed every step", Amnesic(policy))):
            res = evaluate(env, ctl, args.episodes, seed=SEED_BASES[args.split])
            ev = res.events
            print(f"{run}: {name:24s} success {100 * res.success_rate:5.1f} % of {args.episodes} ({args.split}); "
                  f"collision / out of bounds / timeout {ev['collision']} / {ev['out_of_bounds']} / {ev['timeout']}")


if __name__ == "__main__":
    main()
