"""``hppo-uav reproduce``: the paper's tables and figures, train to report (experiments.reproduce)."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    from hppo_uav.experiments.reproduce import reproduce

    return reproduce(args.budget, args.out, args.backend, args.address, args.workers, quiet=args.quiet,
                     report_only=args.report, dry_run=args.dry_run, only=args.only, beside=args.beside)
