"""The ``hppo-uav`` command line.

    hppo-uav demo                       the main job on shipped defaults (a flight, a table, pictures)
    hppo-uav render --scenario S --out flight.png [--gif [PATH]]
    hppo-uav scenario stats|sample|check ...

Bad input prints one line, ``hppo-uav: error: ...``, and exits with code 2; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import NoReturn

from hppo_uav.errors import UserError

CONTROLLERS = ("greedy", "straight")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        print(f"hppo-uav: error: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def _build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hppo-uav", description="UAV maneuvering past static and moving threats.")
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    d = sub.add_parser("demo", help="fly the shipped default on a preset: a table, a PNG and a GIF")
    d.add_argument("--scenario", default="paper-5", help="preset name or scenario YAML (default paper-5)")
    d.add_argument("--episodes", type=int, default=100, help="test episodes (default 100)")
    d.add_argument("--seed", type=int, default=0, help="seed of the first test episode (default 0)")
    d.add_argument("--out", default="out", help="folder for demo.png and demo.gif (default ./out)")
    d.add_argument("--json", action="store_true", help="print the metrics as JSON")

    r = sub.add_parser("render", help="draw one flight like the paper's Fig. 13 (and Fig. 14 with --gif)")
    r.add_argument("--scenario", required=True, help="preset name or scenario YAML")
    r.add_argument("--out", required=True, help="PNG to write")
    r.add_argument("--gif", nargs="?", const=True, default=None,
                   help="also write an animation (to PATH, or next to --out with .gif)")
    r.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    r.add_argument("--controller", choices=CONTROLLERS, default="greedy",
                   help="who flies: greedy (scripted avoidance) or straight (no turning)")
    r.add_argument("--fps", type=int, default=10, help="GIF frames per second (default 10)")

    s = sub.add_parser("scenario", help="generate, inspect and check scenarios")
    ssub = s.add_subparsers(dest="scenario_command", parser_class=_Parser, required=True)
    st = ssub.add_parser("stats", help="share of generated draws rejected by the solvability check")
    st.add_argument("--scenario", action="append", help="preset or YAML (repeatable; default: all presets)")
    st.add_argument("--draws", type=int, default=2000, help="accepted layouts per scenario (default 2000)")
    st.add_argument("--seed", type=int, default=0)
    st.add_argument("--json", action="store_true", help="print JSON")
    sa = ssub.add_parser("sample", help="freeze one generated layout as a fixed-map YAML file")
    sa.add_argument("--scenario", default="paper-5", help="generator preset or YAML (default paper-5)")
    sa.add_argument("--seed", type=int, default=0)
    sa.add_argument("--out", required=True, help="YAML file to write")
    sa.add_argument("--force", action="store_true", help="overwrite an existing file")
    ch = ssub.add_parser("check", help="validate a scenario file and check that a path exists")
    ch.add_argument("file", help="scenario YAML")
    return p


def _controller(name: str, config):
    import numpy as np

    if name == "straight":
        return lambda obs: np.zeros((len(obs), 2))
    from hppo_uav.controllers.greedy import GreedyAvoidController

    return GreedyAvoidController(config)


def _positive(value: int, flag: str) -> int:
    if value < 1:
        raise UserError(f"{flag} must be >= 1, got {value}")
    return value


def _writable_dir(path: Path, flag: str) -> Path:
    if path.exists() and not path.is_dir():
        raise UserError(f"{flag} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{flag} {path}: cannot create folder ({exc.strerror})") from None
    return path


def _cmd_demo(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn
    from rich.table import Table

    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import evaluate
    from hppo_uav.rollout import fly
    from hppo_uav.viz.render import save_gif, save_png

    episodes = _positive(args.episodes, "--episodes")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    env = ManeuverEnv(args.scenario)
    ctl = _controller("greedy", env.config)
    console = Console(stderr=True)
    with Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), console=console, transient=True) as bar:
        task = bar.add_task(f"test episodes on {env.scenario.name}", total=episodes)
        result = evaluate(env, ctl, episodes, seed=args.seed, progress=lambda j: bar.update(task, completed=j))
    flight = fly(env, ctl, seed=args.seed)
    _writable_dir(out, "--out")
    png = save_png(flight, out / "demo.png")
    gif = save_gif(flight, out / "demo.gif")
    if args.json:
        print(json.dumps({"scenario": env.scenario.name, "controller": "greedy", **result.as_dict(),
                          "png": str(png), "gif": str(gif)}, indent=2))
        return 0
    table = Table(title=f"Scripted greedy-avoidance controller on {env.scenario.name} "
                        f"({episodes} episodes, seeds {args.seed}..{args.seed + episodes - 1})")
    table.add_column("metric")
    table.add_column("value", justify="right")
    lo, hi = result.success_ci95
    table.add_row("success rate", f"{100 * result.success_rate:.1f} % (95% CI {100 * lo:.1f}-{100 * hi:.1f})")
    table.add_row("mean range of successful flights", f"{result.mean_range_m:.0f} m")
    table.add_row("mean flight time of successful flights", f"{result.mean_flight_time_s:.0f} s")
    table.add_row("decision time per step (median)", f"{result.decision_us_per_step:.1f} µs")
    for name, count in result.events.items():
        table.add_row(f"episodes ending in {name}", str(count))
    Console().print(table)
    print(f"wrote {png} and {gif} (seed {args.seed}: {flight.event} after {flight.flight_time_s:.0f} s)")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.rollout import fly
    from hppo_uav.viz.render import save_gif, save_png

    png_path = Path(args.out)
    if png_path.suffix.lower() != ".png":
        raise UserError(f"--out {png_path}: must end in .png")
    gif_path = None
    if args.gif is not None:
        gif_path = png_path.with_suffix(".gif") if args.gif is True else Path(args.gif)
        if gif_path.suffix.lower() != ".gif":
            raise UserError(f"--gif {gif_path}: must end in .gif")
    if args.fps < 1:
        raise UserError(f"--fps must be >= 1, got {args.fps}")
    env = ManeuverEnv(args.scenario)
    flight = fly(env, _controller(args.controller, env.config), seed=args.seed)
    for path in (png_path, gif_path):
        if path is not None:
            _writable_dir(path.parent, "--out" if path is png_path else "--gif")
    written = [save_png(flight, png_path)]
    if gif_path is not None:
        written.append(save_gif(flight, gif_path, fps=args.fps))
    print(f"{flight.name} seed {args.seed}: {flight.event} after {flight.flight_time_s:.0f} s, "
          f"{flight.path_length_m:.0f} m flown; wrote {', '.join(map(str, written))}")
    return 0


def _cmd_scenario(args: argparse.Namespace) -> int:
    from hppo_uav.world.scenario import (
        PRESETS,
        FixedMap,
        GeneratorSpec,
        load_scenario,
        map_is_solvable,
        rejection_stats,
        sample_map,
        save_scenario,
    )

    if args.scenario_command == "stats":
        from rich.console import Console
        from rich.table import Table

        draws = _positive(args.draws, "--draws")
        names = args.scenario or list(PRESETS)
        rows = []
        for name in names:
            spec = load_scenario(name)
            if not isinstance(spec, GeneratorSpec):
                raise UserError(f"--scenario {name}: is a fixed map, not a generator")
            rows.append({"scenario": spec.name, **rejection_stats(spec, draws, seed=args.seed)})
        if args.json:
            print(json.dumps(rows, indent=2))
            return 0
        table = Table(title=f"Generated layouts rejected by the solvability check ({draws} accepted each, "
                            f"seed {args.seed})")
        for col in ("scenario", "draws", "rejected share (95% CI)", "threat redraws / layout"):
            table.add_column(col, justify="right")
        for row in rows:
            lo, hi = row["rejected_share_ci95"]
            table.add_row(row["scenario"], str(row["draws"]),
                          f"{100 * row['rejected_share']:.1f} % ({100 * lo:.1f}-{100 * hi:.1f})",
                          f"{row['threat_redraws_per_scenario']:.2f}")
        Console().print(table)
        return 0
    if args.scenario_command == "sample":
        spec = load_scenario(args.scenario)
        if not isinstance(spec, GeneratorSpec):
            raise UserError(f"--scenario {args.scenario}: is a fixed map, not a generator")
        out = Path(args.out)
        if out.suffix.lower() not in (".yaml", ".yml"):
            raise UserError(f"--out {out}: must end in .yaml or .yml")
        if out.exists() and not args.force:
            raise UserError(f"--out {out}: exists; pass --force to overwrite it")
        _writable_dir(out.parent, "--out")
        m = sample_map(spec, args.seed)
        save_scenario(m, out)
        print(f"wrote {out}: {m.name}, {len(m.static_threats)} static + {len(m.moving_threats)} moving threats")
        return 0
    scenario = load_scenario(args.file)
    if isinstance(scenario, FixedMap):
        ok = map_is_solvable(scenario)
        print(f"{args.file}: valid fixed map '{scenario.name}', {scenario.n_threats} threats; "
              f"{'a path exists' if ok else 'NO path from start to target'} at t = 0 "
              f"({GeneratorSpec.grid_cell_m:g} m grid, {GeneratorSpec.path_margin_m:g} m margin)")
        return 0 if ok else 1
    stats = rejection_stats(scenario, 20, seed=0)
    print(f"{args.file}: valid generator '{scenario.name}', {scenario.n_static} static + "
          f"{scenario.n_moving} moving threats; 20 solvable layouts drawn, "
          f"{100 * stats['rejected_share']:.0f} % of draws rejected")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.version:
        from hppo_uav import __version__

        print(__version__)
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    handlers = {"demo": _cmd_demo, "render": _cmd_render, "scenario": _cmd_scenario}
    try:
        return handlers[args.command](args)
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


if __name__ == "__main__":
    raise SystemExit(main())
