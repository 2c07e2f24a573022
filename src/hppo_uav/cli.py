"""The ``hppo-uav`` command line.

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
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import NoReturn

from hppo_uav.controllers import BASELINES as EVAL_ALGOS
from hppo_uav.errors import UserError
from hppo_uav.learners import ALGOS, GENERAL_POLICY, SB3_ALGOS, SHIPPED_POLICIES, shipped_names
from hppo_uav.world.config import REWARD_MODES

CONTROLLERS = ("greedy", "straight")
TRAIN_ALGOS = (*ALGOS, *SB3_ALGOS)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        print(f"hppo-uav: error: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def _seed(text: str) -> int:
    """An argparse type: a seed, a whole number >= 0 (the test seeds count up from it)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"seed must be >= 0, got {value}")
    return value


def _add_shield_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--shield", action="store_true",
                        help="fly behind the safety shield: an action whose look-ahead enters a threat within "
                             "range or leaves the arena is replaced by the nearest safe one")
    parser.add_argument("--shield-steps", type=int, default=None, metavar="N",
                        help="the shield's look-ahead in steps (default 16)")
    parser.add_argument("--shield-margin", type=float, default=None, metavar="M",
                        help="the shield grows each threat by M metres (default 0)")
    parser.add_argument("--shield-check", choices=("hold", "recover"), default=None,
                        help="hold: an action is safe when holding it for the look-ahead is; recover (default): "
                             "when, after one step of it, holding on or some constant action keeps the rest safe")


def _build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hppo-uav", description="UAV maneuvering past static and moving threats.")
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    d = sub.add_parser("demo", help="fly the shipped default on a preset: a table, a PNG and a GIF")
    d.add_argument("--scenario", default="paper-5", help="preset name or scenario YAML (default paper-5)")
    d.add_argument("--episodes", type=int, default=100, help="test episodes (default 100)")
    d.add_argument("--seed", type=_seed, default=0, help="first test seed, counted from the test-seed base (default 0)")
    d.add_argument("--out", default="out", help="folder for demo.png and demo.gif (default ./out)")
    d.add_argument("--json", action="store_true", help="print the metrics as JSON")
    d.add_argument("--controller", choices=("shipped", *CONTROLLERS), default="shipped",
                   help="shipped (a trained policy, default: see --policy), greedy or straight")
    d.add_argument("--policy", default=None, metavar="NAME_OR_FILE",
                   help=f"the trained policy that flies: {GENERAL_POLICY} (one policy for every scenario, "
                        "the default), hppo (the preset's H-PPO policy, the paper's method), a shipped "
                        "policy's name (paper-5), or a run folder or policy file")
    _add_shield_arguments(d)

    t = sub.add_parser("train", help="train H-PPO, PPO or an SB3 baseline; metrics to CSV and TensorBoard")
    t.add_argument("--algo", choices=TRAIN_ALGOS, default="hppo",
                   help="hppo (two levels), ppo (flat), or the Stable-Baselines3 baselines sac, ddpg, sb3-ppo")
    t.add_argument("--scenario", default="paper-5", help="preset name or scenario YAML (default paper-5)")
    t.add_argument("--steps", type=int, default=None,
                   help="environment steps (default: the paper's budget); hppo and ppo round it up to whole "
                        "batches of num_envs x num_steps (32 x 128 = 4096 by default)")
    t.add_argument("--seed", type=int, default=0,
                   help="seeds the networks, the sampling and the training layouts (default 0)")
    t.add_argument("--out", default=None, help="run folder (default runs/ALGO-SCENARIO-sSEED)")
    t.add_argument("--config", default=None, help="YAML or JSON file of TrainConfig settings")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="one setting, e.g. low.learning_rate=1e-4 or world.max_speed_mps=20 (repeatable)")
    t.add_argument("--resume", nargs="?", const=True, default=None, metavar="DIR",
                   help="continue the run in DIR (or in --out) from its checkpoint")
    t.add_argument("--force", action="store_true", help="start afresh in a run folder that holds a run")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument("--teacher", choices=("planner",), default=None,
                   help="flat PPO taught by the full-knowledge planner: behaviour cloning, DAgger, a critic "
                        "warm-up, then PPO from the clone, all within --steps (docs/teacher.md; its settings "
                        "as --set teacher.NAME=VALUE)")

    e = sub.add_parser("evaluate", help="test a policy, the planner or the reactive controller: success, range, "
                       "time, events, decision time, optimality gap")
    e.add_argument("policy", nargs="?", default=None,
                   help="run folder, a policy / checkpoint file (.safetensors or .json), or a shipped "
                        "policy's name (general, paper-5, paper-10, paper-15); or give --algo")
    e.add_argument("--algo", choices=EVAL_ALGOS, default=None,
                   help="instead of a policy: planner (full knowledge, A*) or reactive (potential field, "
                        "the agent's sensors)")
    e.add_argument("--reference", default=None, metavar="JSON",
                   help="a planner's evaluate --json on the same test seeds: adds the optimality gap")
    e.add_argument("--scenario", default=None, help="preset or YAML (default: the one it was trained on)")
    e.add_argument("--episodes", type=int, default=1000, help="test episodes (default 1000)")
    e.add_argument("--seed", type=_seed, default=0, help="first test seed, counted from the test-seed base (default 0)")
    e.add_argument("--json", action="store_true", help="print the metrics as JSON")
    e.add_argument("--png", default=None, help="also draw the first test flight to this PNG")
    e.add_argument("--gif", default=None, help="also animate the first test flight to this GIF")
    e.add_argument("--disturb", action="append", default=[], metavar="NAME=VALUE",
                   help="a disturbance for every test episode, e.g. ray_noise_frac=0.1 "
                        "(repeatable; docs/robustness.md)")
    e.add_argument("--sweep", default=None, metavar="NAME=V1,V2,...",
                   help="a robustness sweep: the same test episodes at each level of one disturbance, e.g. "
                        "wind_mps=0,2,4,6; prints a table and writes a PNG of success against the level")
    e.add_argument("--sweep-png", default=None, metavar="PNG",
                   help="where the sweep's PNG goes (default sweep-NAME.png)")
    e.add_argument("--replay", default=None, metavar="DIR",
                   help="also write a replay page (HTML) of the first test flight ending in each failure "
                        "(collision, out of bounds, timeout) to DIR")
    e.add_argument("--split", choices=("test", "validation"), default="test",
                   help="the held-out test scenarios (default) or the validation ones (for tuning: seeds from 2^33)")
    e.add_argument("--reward", choices=REWARD_MODES, default=None,
                   help="score the flights with this reward (paper or aligned; the flights do not change) "
                        "instead of the policy's own: the mean return in the output")
    _add_shield_arguments(e)

    r = sub.add_parser("render", help="draw one flight like the paper's Fig. 13 (and Fig. 14 with --gif)")
    r.add_argument("--scenario", required=True, help="preset name or scenario YAML")
    r.add_argument("--out", required=True, help="PNG to write")
    r.add_argument("--gif", nargs="?", const=True, default=None,
                   help="also write an animation (to PATH, or next to --out with .gif)")
    r.add_argument("--seed", type=_seed, default=0, help="episode seed (default 0)")
    r.add_argument("--controller", choices=CONTROLLERS, default="greedy",
                   help="who flies: greedy (scripted avoidance) or straight (no turning)")
    r.add_argument("--fps", type=int, default=10, help="GIF frames per second (default 10)")

    rl = sub.add_parser("replay", help="an interactive replay page (one self-contained HTML file) of flights on "
                        "one test scenario: rays, sub-goals, reward terms, other controllers overlaid")
    rl.add_argument("policy", metavar="RUN_OR_POLICY",
                    help="run folder or policy file; planner or reactive; shipped (the shipped H-PPO policy of "
                         "--scenario) or a shipped policy's name (general, paper-5, paper-10, paper-15)")
    rl.add_argument("--scenario", default=None,
                    help="preset or YAML (default: the policy's training scenario, else paper-5)")
    rl.add_argument("--seed", type=int, default=0, help="test seed, counted from the test-seed base as in "
                    "evaluate (default 0)")
    rl.add_argument("--compare", default=None, metavar="A,B,...",
                    help="more flyers on the same scenario, comma-separated, named as RUN_OR_POLICY is")
    rl.add_argument("--out", required=True, help="HTML file to write")

    x = sub.add_parser("export", help="write a policy as ONNX graphs plus contract.json, to fly without this package")
    x.add_argument("policy", metavar="RUN_OR_POLICY", help="run folder, policy file, or a shipped name (paper-5)")
    x.add_argument("--out", required=True, help="folder for model.onnx (high.onnx, low.onnx) and contract.json")

    s = sub.add_parser("scenario", help="generate, inspect and check scenarios")
    ssub = s.add_subparsers(dest="scenario_command", parser_class=_Parser, required=True)
    st = ssub.add_parser("stats", help="share of generated draws rejected by the solvability check")
    st.add_argument("--scenario", action="append", help="preset or YAML (repeatable; default: all presets)")
    st.add_argument("--draws", type=int, default=2000, help="accepted layouts per scenario (default 2000)")
    st.add_argument("--seed", type=_seed, default=0, help="seed of the draws (default 0)")
    st.add_argument("--json", action="store_true", help="print JSON")
    sa = ssub.add_parser("sample", help="freeze one generated layout as a fixed-map YAML file")
    sa.add_argument("--scenario", default="paper-5", help="generator preset or YAML (default paper-5)")
    sa.add_argument("--seed", type=_seed, default=0, help="seed of the layout (default 0)")
    sa.add_argument("--out", required=True, help="YAML file to write")
    sa.add_argument("--force", action="store_true", help="overwrite an existing file")
    ch = ssub.add_parser("check", help="validate a scenario file and check that a path exists")
    ch.add_argument("file", help="scenario YAML")
    gj = ssub.add_parser("import-geojson", help="a GeoJSON file of no-fly zones, start and target as a fixed "
                         "map (docs/polygons.md)")
    gj.add_argument("file", help="GeoJSON: Polygon/MultiPolygon features, Points with role start/target")
    gj.add_argument("--out", required=True, help="YAML file to write")
    gj.add_argument("--margin", type=float, default=50.0, help="arena margin around the features, m (default 50)")
    gj.add_argument("--arena", default=None, metavar="LENGTH,WIDTH",
                    help="arena size in m, features centred and zones cut at its border (default: bounding box "
                         "plus margin)")
    gj.add_argument("--force", action="store_true", help="overwrite an existing file")

    rp = sub.add_parser("reproduce", help="the paper's Tables 3-5 and Figs. 8-15: train, test, tabulate, draw "
                        "(resumable; docs/reproduce.md)")
    rp.add_argument("--budget", required=True, choices=("smoke", "paper", "long"),
                    help="smoke (about a minute, checks the pipeline), paper (the paper's steps, hours), long (10M)")
    rp.add_argument("--out", default=None, help="folder for the results and runs/ (default results/BUDGET)")
    rp.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="local: a pool of processes (default); ray: Ray tasks, locally or on --address")
    rp.add_argument("--address", default=None, metavar="HOST:PORT", help="with --backend ray: an existing cluster")
    rp.add_argument("--workers", type=int, default=None, help="runs at once (default: the machine's cores)")
    rp.add_argument("--report", action="store_true", help="only rewrite the report from the finished runs")
    rp.add_argument("--dry-run", action="store_true", help="print the grid, what is done and a cost estimate")
    rp.add_argument("--quiet", action="store_true", help="no progress display")
    rp.add_argument("--only", nargs="+", default=None, metavar="ALGO",
                    help="run only these methods' runs (e.g. hppo ppo); the report covers every finished run")
    rp.add_argument("--beside", default=None, metavar="DIR",
                    help="another grid's results folder (e.g. results/paper-first-defaults): its success per "
                         "method and preset in a table beside this grid's")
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


SHIPPED = SHIPPED_POLICIES


def shipped_policy(scenario: str) -> Path:
    """The shipped H-PPO policy of a preset (src/hppo_uav/policies/PRESET)."""
    names = shipped_names(presets_only=True)
    if Path(scenario).stem not in names:
        raise UserError(f"no shipped H-PPO policy for {scenario!r} (shipped: {', '.join(names) or 'none'}); "
                        f"use --policy {GENERAL_POLICY}, --controller greedy, or hppo-uav evaluate with your own run")
    return SHIPPED / Path(scenario).stem


def demo_policy(policy: str | None, scenario: str) -> str | Path:
    """What ``demo --policy`` names: the general policy (None or its name), the scenario's H-PPO
    policy (``hppo``), a shipped policy's name, or a run folder or policy file (a path that exists
    wins over a word)."""
    if policy is not None and Path(policy).exists():
        return policy
    if policy is None or policy == GENERAL_POLICY:
        return SHIPPED / GENERAL_POLICY
    if policy == "hppo":
        return shipped_policy(scenario)
    return _policy_source(policy)


def _cmd_demo(args: argparse.Namespace) -> int:
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import TEST_SEED_BASE
    from hppo_uav.rollout import fly
    from hppo_uav.viz.render import save_gif, save_png

    episodes = _positive(args.episodes, "--episodes")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    if args.policy is not None and args.controller != "shipped":
        raise UserError(f"--policy {args.policy}: only the shipped controller flies a policy "
                        f"(drop --controller {args.controller})")
    if args.controller == "shipped":
        from hppo_uav.learners.policy import TrainedPolicy

        source = demo_policy(args.policy, args.scenario)
        ctl = TrainedPolicy.load(source)
        env = _policy_env(ctl, args.scenario)
        shipped = Path(source).resolve().parent == SHIPPED.resolve()
        who = f"{'Shipped' if shipped else 'Trained'} {ctl.describe()}"
        made = {"policy": ctl.describe(), "policy_commit": ctl.meta.get("commit")}
    else:
        env = ManeuverEnv(args.scenario)
        ctl = _controller(args.controller, env.config)
        who = f"Scripted {args.controller} controller"
        made = {}
    shield = _shield_settings(args)
    if shield is not None:
        from hppo_uav.controllers.shield import Shield

        ctl = Shield(ctl, env, shield)
        who += ", behind the safety shield"
        made["shield"] = {"horizon_steps": shield.horizon_steps, "margin_m": shield.margin_m,
                          "check": "recover" if shield.recover else "hold"}
    seed = TEST_SEED_BASE + args.seed
    result = _evaluate_with_bar(env, ctl, episodes, seed)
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
    _writable_dir(out, "--out")
    png = save_png(flight, out / "demo.png")
    gif = save_gif(flight, out / "demo.gif")
    if args.json:
        print(json.dumps({"scenario": env.scenario.name, "controller": args.controller, **made, **result.as_dict(),
                          "png": str(png), "gif": str(gif)}, indent=2))
        return 0
    _print_result(f"{who} on {env.scenario.name} ({episodes} test episodes, test seeds "
                  f"{args.seed}..{args.seed + episodes - 1})", result,
                  {"shield": made["shield"]} if shield is not None else None)
    which = "the first of the test flights to arrive" if flight.event == "arrival" else "no test flight arrived"
    print(f"wrote {png} and {gif}: test seed {args.seed + shown}, {which} "
          f"({flight.event} after {flight.flight_time_s:.0f} s, {flight.path_length_m:.0f} m)")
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
        polygons = f" + {m.n_polygons} polygon" if m.n_polygons else ""
        print(f"wrote {out}: {m.name}, {len(m.static_threats)} static + {len(m.moving_threats)} "
              f"moving{polygons} threats")
        return 0
    if args.scenario_command == "import-geojson":
        return _import_geojson(args)
    scenario = load_scenario(args.file)
    if isinstance(scenario, FixedMap):
        ok = map_is_solvable(scenario)
        polygons = f" + {scenario.n_polygons} polygon" if scenario.n_polygons else ""
        print(f"{args.file}: valid fixed map '{scenario.name}', {scenario.n_threats} circle{polygons} threats; "
              f"{'a path exists' if ok else 'NO path from start to target'} at t = 0 "
              f"({GeneratorSpec.grid_cell_m:g} m grid, {GeneratorSpec.path_margin_m:g} m margin)")
        return 0 if ok else 1
    stats = rejection_stats(scenario, 20, seed=0)
    polygons = f" + {scenario.n_polygons} polygon" if scenario.n_polygons else ""
    what = f"{scenario.n_static} static + {scenario.n_moving} moving{polygons} threats"
    if scenario.mix:  # docs/curriculum.md
        what = f"a mixture of {len(scenario.leaves())} generators (up to {scenario.n_threats} circle threats)"
    elif scenario.family != "random":
        what += f" beside the {scenario.family} family's circles (up to {scenario.n_threats} in all)"
    print(f"{args.file}: valid generator '{scenario.name}', {what}; 20 solvable layouts drawn, "
          f"{100 * stats['rejected_share']:.0f} % of draws rejected")
    return 0


def _import_geojson(args: argparse.Namespace) -> int:
    """``scenario import-geojson``: everything is read and validated before the file is written."""
    import math

    from hppo_uav.world.gis import import_geojson
    from hppo_uav.world.scenario import map_is_solvable, save_scenario

    out = Path(args.out)
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise UserError(f"--out {out}: must end in .yaml or .yml")
    if out.exists() and not args.force:
        raise UserError(f"--out {out}: exists; pass --force to overwrite it")
    if not (math.isfinite(args.margin) and args.margin >= 0):
        raise UserError(f"--margin must be a finite number >= 0, got {args.margin!r}")
    arena = None
    if args.arena is not None:
        try:
            arena = tuple(float(v) for v in args.arena.split(","))
        except ValueError:
            arena = ()
        if len(arena) != 2 or not all(math.isfinite(v) and v > 0 for v in arena):
            raise UserError(f"--arena must be LENGTH,WIDTH in metres (two numbers > 0), got {args.arena!r}")
    m = import_geojson(args.file, margin_m=args.margin, arena_m=arena)
    _writable_dir(out.parent, "--out")
    save_scenario(m, out)
    print(f"wrote {out}: {m.name}, {m.n_polygons} polygon threats ({m.n_polygon_edges} edges), arena "
          f"{m.arena.length_m:.0f} x {m.arena.width_m:.0f} m; "
          f"{'a path exists' if map_is_solvable(m) else 'NO path from start to target'} at t = 0")
    return 0


def _train_config(args: argparse.Namespace):
    """The run's configuration from --config, --algo, --scenario, --seed, --steps and --set: a
    TrainConfig (hppo, ppo) or an SB3Config (sac, ddpg, sb3-ppo), built by learners.run_config."""
    from hppo_uav.learners.run_config import train_config

    return train_config(args.algo, args.scenario, args.seed, args.steps, args.set, args.config)


def _cmd_train(args: argparse.Namespace) -> int:
    from hppo_uav.learners.train import TrainConfig
    from hppo_uav.runlock import hold

    fresh = args.resume is None or args.resume is True
    if not fresh:
        out = Path(args.resume)
        given = [flag for flag, value in (("--set", args.set), ("--steps", args.steps), ("--config", args.config),
                                          ("--out", args.out)) if value]
        if given:
            raise UserError(f"--resume DIR takes every setting from DIR/config.json; drop {', '.join(given)}")
        if not (out / "config.json").is_file():
            raise UserError(f"--resume {out}: no config.json in this folder (not a run folder)")
        try:
            cfg = TrainConfig.from_dict(json.loads((out / "config.json").read_text()), f"{out}/config.json")
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise UserError(f"{out}/config.json: not valid JSON ({exc})") from None
        resume = True
        teacher = None
    else:
        teacher, args.set = _teacher_settings(args)
        cfg = _train_config(args)
        out = Path(args.out or f"runs/{cfg.algo}-{Path(cfg.scenario).stem}-s{cfg.seed}")
        resume = args.resume is True
        if resume and cfg.algo in SB3_ALGOS:
            raise UserError(f"--resume: {cfg.algo} runs (Stable-Baselines3) do not resume; start afresh with --force")
    # One writer per run folder; the folder appears only now, and goes again if the run is refused.
    with hold(out, "--out" if fresh else "--resume"):
        if fresh:
            if cfg.algo in SB3_ALGOS and (out / "policy.json").exists() and not args.force:
                raise UserError(f"--out {out}: holds a trained run already; pass --force to train it afresh")
            taught = (out / "teacher" / "teacher.json").is_file()
            if not resume and ((out / "checkpoint.json").exists() or taught) and not args.force:
                raise UserError(f"--out {out}: holds a run already; pass --resume to continue it or --force to "
                                "start afresh")
            if resume and not (out / "checkpoint.json").exists() and not taught:
                raise UserError(f"--resume: {out} holds no checkpoint.json")
        if cfg.algo in SB3_ALGOS:
            return _train_sb3(cfg, out, args.quiet)
        if teacher is not None or (resume and (out / "teacher" / "teacher.json").is_file()):
            return _train_teacher(cfg, teacher, out, resume, args.quiet)
        return _train_ppo(cfg, out, resume, args.quiet)


def _train_ppo(cfg, out: Path, resume: bool, quiet: bool) -> int:
    from hppo_uav.learners.train import SuspectSettingWarning, Trainer

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SuspectSettingWarning)
        trainer = Trainer(cfg, out, resume=resume)
    for w in caught:  # one line each, saying why (as Stable-Baselines3 warns)
        if issubclass(w.category, SuspectSettingWarning):
            print(f"hppo-uav: warning: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    total = cfg.iterations * cfg.batch_steps
    if total != cfg.total_steps:
        print(f"hppo-uav: note: {cfg.total_steps:,} steps rounded up to {total:,}, whole batches of "
              f"num_envs x num_steps = {cfg.batch_steps:,}", file=sys.stderr)
    with _training_bar(f"{cfg.algo} on {cfg.scenario}", total, trainer.global_step, quiet) as progress:
        row = _stopped_or(lambda: trainer.run(progress), out)
    if isinstance(row, int):
        return row
    if not row:
        print(f"{out}: already trained for {trainer.global_step:,} steps; wrote {out}/policy.safetensors")
        return 0
    print(f"trained {cfg.algo} on {cfg.scenario} for {trainer.global_step:,} steps (seed {cfg.seed}); "
          f"last iteration: success {100 * row.get('charts/success_rate', float('nan')):.0f} %, "
          f"{row['charts/SPS']:,.0f} steps/s; wrote {out}/policy.safetensors")
    return 0


def _stopped_or(train, out: Path):
    """``train()``'s last metrics, or the command's exit code where the run was interrupted (130,
    checkpoint saved) or diverged (1, the last good checkpoint kept), said in one line."""
    from hppo_uav.learners.ppo import NonFiniteError
    from hppo_uav.learners.train import Interrupted

    try:
        return train()
    except Interrupted as exc:
        print(f"hppo-uav: interrupted: {exc}", file=sys.stderr)
        return 130
    except NonFiniteError as exc:
        print(f"hppo-uav: error: {exc}; the last good checkpoint is kept in {out}", file=sys.stderr)
        return 1


def _teacher_settings(args: argparse.Namespace):
    """--teacher's settings (the ``teacher.NAME=VALUE`` items of --set) and the other --set items."""
    mine = [item for item in args.set if item.startswith("teacher.")]
    rest = [item for item in args.set if not item.startswith("teacher.")]
    if mine and args.teacher is None:
        raise UserError(f"--set {mine[0]}: teacher settings need --teacher planner")
    if args.teacher is None:
        return None, rest
    from hppo_uav.learners.run_config import parse_value
    from hppo_uav.learners.teacher import TeacherConfig

    sets = {}
    for item in mine:
        key, sep, value = item.partition("=")
        if not sep:
            raise UserError(f"--set {item!r}: expected KEY=VALUE")
        sets[key[len("teacher."):]] = parse_value(value)
    return TeacherConfig.from_sets(dict(sets, teacher=args.teacher)), rest


def _train_teacher(cfg, teacher, out: Path, resume: bool, quiet: bool) -> int:
    from hppo_uav.learners.teacher import TeacherRun

    if resume:
        run = TeacherRun.from_folder(out)
        if teacher is not None and TeacherRun(cfg, teacher, out).teacher != run.teacher:
            raise UserError(f"--resume: {out} holds a teacher run with other teacher settings "
                            f"({out}/teacher/teacher.json); drop the teacher's --set items")
    else:
        run = TeacherRun(cfg, teacher, out)

    def say(line: str) -> None:
        if not quiet:
            print(line, file=sys.stderr)

    row = _stopped_or(lambda: run.run(say, make_bar=lambda title, total, done: _training_bar(title, total, done, quiet),
                                      fresh=not resume), out)
    if isinstance(row, int):
        return row
    print(f"trained {cfg.algo} with the planner teacher on {cfg.scenario} for {row['env_steps']:,} env steps "
          f"({row['teacher_steps']:,} flown by the teacher's stages, the rest PPO; seed {cfg.seed}); "
          f"wrote {out}/policy.safetensors")
    return 0


@contextmanager
def _training_bar(title: str, total: int, completed: int, quiet: bool):
    """A progress bar of env steps with steps/s, success and return; yields ``progress(step, row)``."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    columns = ["[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[sps]} steps/s  success {task.fields[success]}  return {task.fields[ret]}"),
               TimeRemainingColumn()]
    with Progress(*columns, console=Console(stderr=True), disable=quiet) as bar:
        task = bar.add_task(title, total=total, completed=completed, sps="-", success="-", ret="-")

        def progress(step: int, row: dict) -> None:
            succ = row.get("charts/success_rate", float("nan"))
            bar.update(task, completed=step, sps=f"{row['charts/SPS']:,.0f}",
                       success="-" if succ != succ else f"{100 * succ:.0f} %",
                       ret=f"{row['charts/episodic_return']:.1f}")

        yield progress


def _train_sb3(cfg, out: Path, quiet: bool) -> int:
    from hppo_uav.learners.baselines import train_sb3
    from hppo_uav.learners.ppo import NonFiniteError

    with _training_bar(f"{cfg.algo} on {cfg.scenario}", cfg.total_steps, 0, quiet) as progress:
        try:
            row = train_sb3(cfg, out, progress)
        except KeyboardInterrupt:
            print(f"hppo-uav: interrupted: {cfg.algo} runs do not resume; train again with --force", file=sys.stderr)
            return 130
        except NonFiniteError as exc:
            print(f"hppo-uav: error: {exc}", file=sys.stderr)
            return 1
    print(f"trained {cfg.algo} on {cfg.scenario} for {row.get('global_step', cfg.total_steps):,} steps "
          f"(seed {cfg.seed}); last window: success {100 * row.get('charts/success_rate', float('nan')):.0f} %; "
          f"wrote {out}/policy.safetensors")
    return 0


def _load_reference(path: str, seed: int, episodes: int) -> dict:
    """A planner's ``evaluate --json`` on the same test seeds, with at least as many episodes (its
    per-episode records, and for the hybrid A* planner each scenario's outcome)."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise UserError(f"--reference {path}: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise UserError(f"--reference {path}: not valid JSON (expected the output of evaluate --json)") from None
    per = data.get("per_episode") if isinstance(data, dict) else None
    if not isinstance(per, dict) or not {"event", "length_m"} <= set(per):
        raise UserError(f"--reference {path}: holds no per-episode records (expected the output of evaluate --json)")
    seeds = data.get("test_seeds")
    first = seeds[0] if isinstance(seeds, list) and seeds else None
    if first != seed:
        raise UserError(f"--reference {path}: starts at test seed {first}, this evaluation at {seed}: the "
                        "episodes would not match")
    if data.get("algo") != "planner":
        raise UserError(f"--reference {path}: is an evaluation of {data.get('algo')!r}, not of the planner "
                        "(make it with evaluate --algo planner --json)")
    events, lengths = per["event"], per["length_m"]
    if not (isinstance(events, list) and isinstance(lengths, list) and len(events) == len(lengths)
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in lengths)):
        raise UserError(f"--reference {path}: its per-episode records are malformed")
    if len(events) < episodes:
        raise UserError(f"--reference {path}: holds {len(events)} episodes, this evaluation runs {episodes}: "
                        f"give --episodes {len(events)} or fewer, or a longer reference")
    if not isinstance(data.get("scenario"), str):
        raise UserError(f"--reference {path}: does not name its scenario")
    from hppo_uav.evaluation import near_optimal_plans

    try:
        include = near_optimal_plans(data)
    except (TypeError, ValueError, AttributeError):
        raise UserError(f"--reference {path}: its planner records are malformed") from None
    if include is not None and len(include) < episodes:
        raise UserError(f"--reference {path}: its planner records cover {len(include)} episodes, not {episodes}")
    return data


def _print_result(title: str, result, extra: dict | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    table.add_column("metric")
    table.add_column("value", justify="right")
    lo, hi = result.success_ci95
    table.add_row("success rate", f"{100 * result.success_rate:.1f} % (95% CI {100 * lo:.1f}-{100 * hi:.1f})")
    table.add_row("mean range of successful flights", f"{result.mean_range_m:.0f} m")
    table.add_row("mean flight time of successful flights", f"{result.mean_flight_time_s:.0f} s")
    table.add_row(f"mean return ({(extra or {}).get('reward_mode', 'paper')} reward)", f"{result.mean_return:.1f}")
    table.add_row("decision time per step (median)", f"{result.decision_us_per_step:.1f} µs")
    table.add_row("decision time per episode (mean)", f"{result.decision_ms_per_episode:.2f} ms")
    for name, count in result.events.items():
        table.add_row(f"episodes ending in {name}", str(count))
    extra = extra or {}
    if "planner" in extra:
        p = extra["planner"]
        table.add_row("plans: solved / unsolvable (proved) / not found",
                      " / ".join(str(p["outcomes"][o]) for o in ("solved", "unsolvable", "not found")))
        table.add_row("planning time per scenario (median / max)",
                      f"{p['compute_ms_median']:.0f} / {p['compute_ms_max']:.0f} ms")
    if "success_over_planner_solved" in extra:
        o = extra["success_over_planner_solved"]
        lo, hi = o["success_ci95"]
        table.add_row("success rate over the planner-solved scenarios",
                      f"{100 * o['success_rate']:.1f} % (95% CI {100 * lo:.1f}-{100 * hi:.1f}), n = {o['episodes']}")
    if "shield" in extra:
        sh = extra["shield"]
        table.add_row("shield interventions / decisions", f"{sh['interventions']} / {sh['decisions']}")
    if "optimality_gap" in extra:
        g = extra["optimality_gap"]
        lo, hi = g["excess_length_pct_ci95"]
        n = g["episodes_both_arrived"]
        table.add_row("path length over the planner's (both arrived)",
                      f"{g['excess_length_pct']:+.1f} % (95% CI {lo:.1f}-{hi:.1f}), n = {n}" if n
                      else "no episode where both arrived")
    Console().print(table)


def _evaluate_with_bar(env, ctl, episodes: int, seed: int):
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from hppo_uav.evaluation import evaluate

    with Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(f"test episodes on {env.scenario.name}", total=episodes)
        return evaluate(env, ctl, episodes, seed=seed, progress=lambda j: bar.update(task, completed=j))


def _policy_env(policy, scenario: str | None):
    from hppo_uav.evaluation import policy_env

    return policy_env(policy, scenario)


RUN_FOLDER_FILES = ("config.json", "checkpoint.json", "policy.json")
"""A folder holding one of these is a run folder: one writer at a time (hppo_uav.runlock)."""


def _run_folders(*outputs: tuple[str, str | None]) -> dict[Path, str]:
    """The run folders that outputs (flag, path or None) would be written into, with their flag."""
    found: dict[Path, str] = {}
    for flag, path in outputs:
        if path is not None:
            folder = Path(path).parent
            if any((folder / name).is_file() for name in RUN_FOLDER_FILES):
                found.setdefault(folder.resolve(), flag)
    return found


def _refuse_busy_run_folders(*outputs: tuple[str, str | None]) -> None:
    """Refuse at once, before the work, to write into a run folder another process holds."""
    from hppo_uav.runlock import holder_of

    for folder, flag in _run_folders(*outputs).items():
        holder = holder_of(folder)
        if holder is not None:
            raise UserError(f"{flag}: {folder} is in use by another hppo-uav process ({holder}); wait for it "
                            "to finish or write elsewhere")


@contextmanager
def _holding_run_folders(*outputs: tuple[str, str | None]):
    """Hold the lock of every run folder the outputs go into while they are written."""
    from contextlib import ExitStack

    from hppo_uav.runlock import hold

    with ExitStack() as stack:
        for folder, flag in _run_folders(*outputs).items():
            stack.enter_context(hold(folder, flag))
        yield


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from hppo_uav.evaluation import SEED_BASES
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.rollout import fly

    episodes = _positive(args.episodes, "--episodes")
    for flag, value, ext in (("--png", args.png, ".png"), ("--gif", args.gif, ".gif")):
        if value is not None and Path(value).suffix.lower() != ext:
            raise UserError(f"{flag} {value}: must end in {ext}")
    if args.replay is not None and Path(args.replay).exists() and not Path(args.replay).is_dir():
        raise UserError(f"--replay {args.replay}: exists and is not a folder")
    if (args.policy is None) == (args.algo is None):
        raise UserError("give either a policy (run folder or file) or --algo planner|reactive, not both or neither")
    if args.split != "test" and (args.reference or args.replay or args.sweep):
        raise UserError("--reference, --replay and --sweep use the test scenarios; drop --split validation")
    base = SEED_BASES[args.split]
    reference = _load_reference(args.reference, args.seed, episodes) if args.reference else None
    _refuse_busy_run_folders(("--png", args.png), ("--gif", args.gif))
    fixed = _disturb_values(args.disturb)
    shield = _shield_settings(args)
    if args.sweep is not None:
        if shield is not None:
            raise UserError("--shield works with a plain evaluation, not with --sweep")
        return _sweep(args, episodes, fixed)
    trained: dict = {}
    if args.algo is not None:
        from hppo_uav.controllers import baseline_controller
        from hppo_uav.envs.single import ManeuverEnv

        env = ManeuverEnv(args.scenario or "paper-5")
        if fixed:
            env = _with_disturbances(env, fixed)
        env = _with_reward(env, args.reward)
        ctl = baseline_controller(args.algo, env)
        algo, title = args.algo, ("planner (full knowledge)" if args.algo == "planner"
                                  else "reactive controller (potential field)")
    else:
        ctl = TrainedPolicy.load(_policy_source(args.policy))
        env = _policy_env(ctl, args.scenario)
        if fixed:
            env = _with_disturbances(env, fixed)
        env = _with_reward(env, args.reward)
        algo, title = ctl.algo, ctl.describe()
        trained = {"trained_commit": ctl.meta.get("commit", "unknown")}  # the code that trained the policy
    if shield is not None:
        from hppo_uav.controllers.shield import Shield

        ctl = Shield(ctl, env, shield)
        title += ", behind the safety shield"
    if reference is not None and reference["scenario"] != env.scenario.name:
        raise UserError(f"--reference {args.reference}: made on scenario {reference['scenario']!r}, this "
                        f"evaluation runs on {env.scenario.name!r}: the episodes would not match")
    result = _evaluate_with_bar(env, ctl, episodes, base + args.seed)
    from hppo_uav.learners.train import git_commit

    # commit: the code that flew it
    extra: dict = {"reward_mode": env.config.reward.mode, "commit": git_commit(), **trained}
    if args.algo == "planner":
        extra["planner"] = ctl.summary()
    if shield is not None:
        extra["shield"] = {"horizon_steps": shield.horizon_steps, "margin_m": shield.margin_m,
                           "check": "recover" if shield.recover else "hold",
                           "interventions": ctl.interventions, "decisions": ctl.decisions}
    if reference is not None:
        from hppo_uav.evaluation import near_optimal_plans, optimality_gap, success_over_planner_solved

        extra["optimality_gap"] = optimality_gap(result.per_episode, reference["per_episode"],
                                                 near_optimal_plans(reference))
        over_solved = success_over_planner_solved(result.per_episode, reference)
        if over_solved is not None:
            extra["success_over_planner_solved"] = over_solved
    written = []
    if args.png or args.gif:
        from hppo_uav.viz.render import save_gif, save_png

        flight = fly(env, ctl, seed=base + args.seed)
        with _holding_run_folders(("--png", args.png), ("--gif", args.gif)):
            if args.png:
                _writable_dir(Path(args.png).parent, "--png")
                written.append(str(save_png(flight, Path(args.png))))
            if args.gif:
                _writable_dir(Path(args.gif).parent, "--gif")
                written.append(str(save_gif(flight, Path(args.gif))))
    if args.replay is not None:
        from hppo_uav.learners import ALGO_NAMES
        from hppo_uav.replays import failure_pages

        pages = failure_pages(env, ctl, ALGO_NAMES.get(algo, algo), result.per_episode["event"], args.seed,
                              _writable_dir(Path(args.replay), "--replay"))
        written += [str(p) for p in pages]
        if not pages:
            print(f"--replay: no page written, no test episode of {episodes} failed", file=sys.stderr)
    if args.json:
        print(json.dumps({"policy": None if args.policy is None else str(args.policy), "algo": algo,
                          "scenario": env.scenario.name, "split": args.split,
                          f"{args.split}_seeds": [args.seed, args.seed + episodes - 1],
                          **result.as_dict(), **extra}, indent=2))
        return 0
    _print_result(f"{title}: {episodes} {args.split} episodes on {env.scenario.name} "
                  f"({args.split} seeds {args.seed}..{args.seed + episodes - 1})", result, extra)
    if written:
        print("wrote " + ", ".join(written))
    return 0


def _shield_settings(args: argparse.Namespace):
    """The shield's settings from --shield (and --shield-steps, --shield-margin), or None."""
    if not args.shield:
        if args.shield_steps is not None or args.shield_margin is not None or args.shield_check is not None:
            raise UserError("--shield-steps, --shield-margin and --shield-check need --shield")
        return None
    from hppo_uav.controllers.shield import ShieldConfig

    kw = {}
    if args.shield_steps is not None:
        kw["horizon_steps"] = _positive(args.shield_steps, "--shield-steps")
    if args.shield_margin is not None:
        if not args.shield_margin >= 0:
            raise UserError(f"--shield-margin must be >= 0, got {args.shield_margin}")
        kw["margin_m"] = args.shield_margin
    if args.shield_check is not None:
        kw["recover"] = args.shield_check == "recover"
    return ShieldConfig(**kw)


def _policy_source(policy: str) -> str:
    """A run folder or policy file as given, or a shipped policy's name (paper-5) as its file."""
    if not Path(policy).exists() and (SHIPPED / f"{policy}.json").is_file():
        return str(SHIPPED / policy)
    return policy


def _cmd_export(args: argparse.Namespace) -> int:
    from hppo_uav.export import export_policy

    written = export_policy(_policy_source(args.policy), args.out)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _with_reward(env, mode: str | None):
    """The same env scored with reward ``mode`` (None: unchanged)."""
    if mode is None or mode == env.config.reward.mode:
        return env
    from hppo_uav.envs.single import ManeuverEnv

    config = dataclasses.replace(env.config, reward=dataclasses.replace(env.config.reward, mode=mode))
    return ManeuverEnv(env.scenario, config=config)


def _disturb_values(items: list[str]) -> dict[str, float]:
    from hppo_uav.world.config import DISTURBANCES

    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in DISTURBANCES:
            raise UserError(f"--disturb {item!r}: expected NAME=VALUE with NAME one of {', '.join(DISTURBANCES)}")
        try:
            out[key] = float(value)
        except ValueError:
            raise UserError(f"--disturb {item!r}: the value must be a number") from None
    return out


def _with_disturbances(env, values: dict[str, float]):
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.robustness import with_disturbances

    return ManeuverEnv(env.scenario, config=with_disturbances(env.config, values))


def _sweep(args: argparse.Namespace, episodes: int, fixed: dict[str, float]) -> int:
    """``evaluate --sweep NAME=V1,V2,...``: a table with 95 % CIs and a PNG of success against the level."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn
    from rich.table import Table

    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import TEST_SEED_BASE
    from hppo_uav.robustness import parse_levels, sweep, sweep_png, sweep_rows, with_disturbances

    name, levels = parse_levels(args.sweep)
    if name in fixed:
        raise UserError(f"--disturb {name}: is the swept disturbance")
    png = Path(args.sweep_png or f"sweep-{name}.png")
    if png.suffix.lower() != ".png":
        raise UserError(f"--sweep-png {png}: must end in .png")
    if args.png or args.gif or args.replay or args.reference:
        raise UserError("--sweep does not combine with --png, --gif, --replay or --reference")
    if args.algo is not None:
        from hppo_uav.controllers import baseline_controller

        base_env = ManeuverEnv(args.scenario or "paper-5")
        algo, title = args.algo, args.algo

        def controller(env):
            return baseline_controller(args.algo, env)
    else:
        from hppo_uav.learners.policy import TrainedPolicy

        policy = TrainedPolicy.load(args.policy)
        base_env = _policy_env(policy, args.scenario)
        algo, title = policy.algo, policy.describe()

        def controller(env):
            return policy
    base = with_disturbances(base_env.config, fixed)
    for level in levels:  # every level checked before any episode flies
        with_disturbances(base, {name: level})
    scenario = base_env.scenario
    with Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(f"{name} sweep on {scenario.name}", total=episodes * len(levels))
        results = sweep(lambda world: ManeuverEnv(scenario, config=world), base, controller, name, levels,
                        episodes, TEST_SEED_BASE + args.seed,
                        progress=lambda n, j: bar.update(task, completed=n * episodes + j))
    _writable_dir(png.parent, "--sweep-png")
    fixed_text = ", ".join(f"{k}={v:g}" for k, v in fixed.items())
    caption = (f"{title}: {episodes} test episodes per level on {scenario.name}"
               + (f", with {fixed_text}" if fixed_text else ""))
    sweep_png(results, name, caption, png)
    rows = sweep_rows(results)
    if args.json:
        print(json.dumps({"policy": None if args.policy is None else str(args.policy), "algo": algo,
                          "scenario": scenario.name, "test_seeds": [args.seed, args.seed + episodes - 1],
                          "sweep": name, "fixed_disturbances": fixed, "levels": rows, "png": str(png)}, indent=2))
        return 0
    table = Table(title=caption)
    for col in (name, "success rate (95% CI)", "mean range (m)", "collision", "out of bounds", "timeout"):
        table.add_column(col, justify="right")
    for r in rows:
        lo, hi = r["success_ci95"]
        ev = r["events"]
        table.add_row(f"{r['level']:g}", f"{100 * r['success_rate']:.1f} % ({100 * lo:.1f}-{100 * hi:.1f})",
                      f"{r['mean_range_m']:.0f}", str(ev.get("collision", 0)), str(ev.get("out_of_bounds", 0)),
                      str(ev.get("timeout", 0)))
    Console().print(table)
    print(f"wrote {png}")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from hppo_uav.replays import replay

    page, entries = replay(args.policy, args.scenario, args.seed, args.compare, args.out)
    flights = "; ".join(f"{e.label}: {e.flight.event.replace('_', ' ')} after {e.flight.flight_time_s:.0f} s"
                        for e in entries)
    print(f"wrote {page} ({page.stat().st_size / 1e3:.0f} kB): {flights}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from hppo_uav.experiments.reproduce import reproduce

    return reproduce(args.budget, args.out, args.backend, args.address, args.workers, quiet=args.quiet,
                     report_only=args.report, dry_run=args.dry_run, only=args.only, beside=args.beside)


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
    handlers = {"demo": _cmd_demo, "render": _cmd_render, "scenario": _cmd_scenario, "train": _cmd_train,
                "evaluate": _cmd_evaluate, "reproduce": _cmd_reproduce, "replay": _cmd_replay,
                "export": _cmd_export}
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
