"""The ``hppo-uav`` command line, one module per command.

    hppo-uav demo                       the main job on shipped defaults (a flight, a table, pictures)
    hppo-uav train --algo hppo|ppo|sac|ddpg|sb3-ppo --scenario paper-5 --steps N --seed S --out DIR [--resume]
    hppo-uav evaluate RUN_OR_CHECKPOINT --scenario paper-5 --episodes N [--json] [--reference PLANNER.json]
    hppo-uav evaluate --algo planner|reactive --scenario paper-5 --episodes N [--json]
    hppo-uav evaluate ... --replay DIR  also a replay page of the first failure of each kind
    hppo-uav evaluate ... --sweep wind_mps=0,2,4,6 [--disturb ray_noise_frac=0.1]   robustness sweep
    hppo-uav render --scenario S --out flight.png [--gif [PATH]]
    hppo-uav replay RUN_OR_POLICY|planner|reactive|shipped [--scenario S] [--seed K] [--compare A,B] --out flight.html
    hppo-uav scenario stats|sample|check|import-geojson ...
    hppo-uav export RUN_OR_POLICY --out DIR   ONNX graphs and contract.json (needs the export extra)
    hppo-uav reproduce --budget smoke|paper|long --out DIR [--backend local|ray [--address HOST:PORT]]

Bad input prints one line, ``hppo-uav: error: ...``, and exits with code 2; nothing is written.
The flags live in ``parser``; each command's work in its own module (``demo``, ``train``, ...), whose
``run(args)`` returns the exit code; what several commands share in ``common``. Nothing outside this
package imports it but ``hppo_uav/__main__.py`` (tests/test_layers.py checks).
"""

from __future__ import annotations

import sys

from hppo_uav.cli import demo, evaluate, export, render, replay, reproduce, scenario, train
from hppo_uav.cli.parser import build_parser
from hppo_uav.errors import UserError

COMMANDS = {"demo": demo.run, "render": render.run, "scenario": scenario.run, "train": train.run,
            "evaluate": evaluate.run, "reproduce": reproduce.run, "replay": replay.run, "export": export.run}
"""Each subcommand's ``run(args) -> exit code``."""


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version:
        from hppo_uav import __version__

        print(__version__)
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return COMMANDS[args.command](args)
    except UserError as exc:
        print(f"hppo-uav: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output that cannot be written
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"hppo-uav: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hppo-uav: interrupted", file=sys.stderr)
        return 130
