"""A SHA-256 digest of what the circle world does: compare two checkouts bit for bit.

    PYTHONPATH=CHECKOUT/src python benchmarks/world_digest.py

300 steps of uniform random actions (seed 0) on paper-5, paper-10 and paper-15, batches of 8 and
128 envs, in the paper and the rich observation and in a disturbed world (wind, gusts, ray noise):
the observations, rewards, flags, events, costs, clearances and reward terms of every step; then
the planner's plans (status and actions) for six paper-10 layouts. Two checkouts that print the
same digest step the circle world identically.
"""

from __future__ import annotations

import hashlib

import numpy as np


def main() -> None:
    import hppo_uav
    from hppo_uav import ManeuverEnv
    from hppo_uav.controllers.planner import Planner
    from hppo_uav.world.scenario import PRESETS, sample_map

    h = hashlib.sha256()
    configs = [None, {"observation": "rich", "n_rays": 16},
               {"disturbances": {"wind_mps": 2.0, "ray_noise_frac": 0.05, "gust_std_mps": 1.0}}]
    for scenario in ("paper-5", "paper-15", "paper-10"):
        for cfg in configs:
            for n in (8, 128):
                env = hppo_uav.make_vec_env(n, scenario, config=cfg)
                obs, _ = env.reset(seed=3)
                h.update(obs.tobytes())
                rng = np.random.default_rng(0)
                for _ in range(300):
                    obs, r, te, tr, info = env.step(rng.uniform(-1, 1, (n, 2)))
                    for a in (obs, r, te, tr, info["event"], info["cost"], info["clearance_m"],
                              *info["reward_terms"].values()):
                        h.update(np.ascontiguousarray(a).tobytes())
    for seed in range(6):
        env = ManeuverEnv(sample_map(PRESETS["paper-10"], seed))
        env.reset(seed=0)
        plan = Planner(env.config, (1000.0, 600.0)).plan_env(env)
        h.update(plan.status.encode())
        h.update(plan.actions.tobytes())
    print(h.hexdigest())


if __name__ == "__main__":
    main()
