"""The argument parser of every ``hppo-uav`` command: flags, choices and help texts."""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn

from hppo_uav.controllers import BASELINES as EVAL_ALGOS
from hppo_uav.learners import ALGOS, GENERAL_POLICY, SB3_ALGOS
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


def build_parser() -> argparse.ArgumentParser:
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
    rp.add_argument("--beside", action="append", default=None, metavar="DIR",
                    help="another grid's results folder (e.g. results/paper-first-defaults): its success per "
                         "method and preset in a table beside this grid's (repeatable: one table per folder)")
    return p
