"""``hppo-uav replay``: an interactive replay page of flights on one test scenario."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    from hppo_uav.replays import replay

    page, entries = replay(args.policy, args.scenario, args.seed, args.compare, args.out)
    flights = "; ".join(f"{e.label}: {e.flight.event.replace('_', ' ')} after {e.flight.flight_time_s:.0f} s"
                        for e in entries)
    print(f"wrote {page} ({page.stat().st_size / 1e3:.0f} kB): {flights}")
    return 0
