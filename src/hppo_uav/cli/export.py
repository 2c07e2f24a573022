"""``hppo-uav export``: a policy as ONNX graphs and contract.json."""

from __future__ import annotations

import argparse

from hppo_uav.learners import policy_path


def run(args: argparse.Namespace) -> int:
    from hppo_uav.export import export_policy

    written = export_policy(policy_path(args.policy), args.out)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
