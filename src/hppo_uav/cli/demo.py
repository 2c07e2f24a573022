"""``hppo-uav demo``: the main job on shipped defaults (a table of test flights, a PNG and a GIF)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hppo_uav.cli.common import (
    evaluate_with_bar,
    positive,
    print_result,
    scripted_controller,
    shield_settings,
    writable_dir,
)
from hppo_uav.errors import UserError
from hppo_uav.learners import GENERAL_POLICY, SHIPPED_POLICIES, policy_path, shipped_names


def shipped_policy(scenario: str) -> Path:
    """The shipped H-PPO policy of a preset (src/hppo_uav/policies/PRESET)."""
    names = shipped_names(presets_only=True)
    if Path(scenario).stem not in names:
        raise UserError(f"no shipped H-PPO policy for {scenario!r} (shipped: {', '.join(names) or 'none'}); "
                        f"use --policy {GENERAL_POLICY}, --controller greedy, or hppo-uav evaluate with your own run")
    return SHIPPED_POLICIES / Path(scenario).stem


def demo_policy(policy: str | None, scenario: str) -> str | Path:
    """What ``demo --policy`` names: the general policy (None or its name), the scenario's H-PPO
    policy (``hppo``), a shipped policy's name, or a run folder or policy file (a path that exists
    wins over a word)."""
    if policy is not None and Path(policy).exists():
        return policy
    if policy is None or policy == GENERAL_POLICY:
        return SHIPPED_POLICIES / GENERAL_POLICY
    if policy == "hppo":
        return shipped_policy(scenario)
    return policy_path(policy)


def run(args: argparse.Namespace) -> int:
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import TEST_SEED_BASE
    from hppo_uav.rollout import fly
    from hppo_uav.viz.render import save_gif, save_png

    episodes = positive(args.episodes, "--episodes")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    if args.policy is not None and args.controller != "shipped":
        raise UserError(f"--policy {args.policy}: only the shipped controller flies a policy "
                        f"(drop --controller {args.controller})")
    if args.controller == "shipped":
        from hppo_uav.evaluation import policy_env
        from hppo_uav.learners.policy import TrainedPolicy

        source = demo_policy(args.policy, args.scenario)
        ctl = TrainedPolicy.load(source)
        env = policy_env(ctl, args.scenario)
        shipped = Path(source).resolve().parent == SHIPPED_POLICIES.resolve()
        who = f"{'Shipped' if shipped else 'Trained'} {ctl.describe()}"
        made = {"policy": ctl.describe(), "policy_commit": ctl.meta.get("commit")}
    else:
        env = ManeuverEnv(args.scenario)
        ctl = scripted_controller(args.controller, env.config)
        who = f"Scripted {args.controller} controller"
        made = {}
    shield = shield_settings(args)
    if shield is not None:
        from hppo_uav.controllers.shield import Shield

        ctl = Shield(ctl, env, shield)
        who += ", behind the safety shield"
        made["shield"] = {"horizon_steps": shield.horizon_steps, "margin_m": shield.margin_m,
                          "check": "recover" if shield.recover else "hold"}
    seed = TEST_SEED_BASE + args.seed
    result = evaluate_with_bar(env, ctl, episodes, seed)
    if shield is not None:
        made["shield"].update(interventions=ctl.interventions, decisions=ctl.decisions)
    # The picture: the first test flight that arrives (the first one, if none does).
    shown = 0
    for j in range(episodes):
        flight = fly(env, ctl, seed=seed + j)
        if flight.event == "arrival":
            shown = j
            break
    else:
        flight = fly(env, ctl, seed=seed)
    writable_dir(out, "--out")
    png = save_png(flight, out / "demo.png")
    gif = save_gif(flight, out / "demo.gif")
    if args.json:
        print(json.dumps({"scenario": env.scenario.name, "controller": args.controller, **made, **result.as_dict(),
                          "png": str(png), "gif": str(gif)}, indent=2))
        return 0
    print_result(f"{who} on {env.scenario.name} ({episodes} test episodes, test seeds "
                  f"{args.seed}..{args.seed + episodes - 1})", result,
                  {"shield": made["shield"]} if shield is not None else None)
    which = "the first of the test flights to arrive" if flight.event == "arrival" else "no test flight arrived"
    print(f"wrote {png} and {gif}: test seed {args.seed + shown}, {which} "
          f"({flight.event} after {flight.flight_time_s:.0f} s, {flight.path_length_m:.0f} m)")
    return 0
