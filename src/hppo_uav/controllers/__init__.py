"""Controllers without learning: the reactive baseline and the full-knowledge planner."""

from __future__ import annotations

BASELINES = ("planner", "reactive")


def baseline_controller(name: str, env):
    """The planner (full knowledge of ``env``, a ``ManeuverEnv``) or the reactive potential field
    (the agent's observation only), as a controller for ``rollout.fly`` and ``evaluate``."""
    if name == "planner":
        from hppo_uav.controllers.planner import PlannerController

        return PlannerController(env)
    if name == "reactive":
        from hppo_uav.controllers.greedy import GreedyAvoidController

        return GreedyAvoidController(env.config)
    raise ValueError(f"unknown baseline controller {name!r} (known: {', '.join(BASELINES)})")
