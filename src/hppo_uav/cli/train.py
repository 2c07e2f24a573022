"""``hppo-uav train``: H-PPO, flat PPO (alone or taught by the planner) or an SB3 baseline, with a
progress bar; interrupted H-PPO and flat PPO runs resume from their checkpoint (SB3 runs do not)."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from contextlib import contextmanager
from pathlib import Path

from hppo_uav.errors import UserError
from hppo_uav.learners import SB3_ALGOS


def config_from_args(args: argparse.Namespace):
    """The run's configuration from --config, --algo, --scenario, --seed, --steps and --set: a
    TrainConfig (hppo, ppo) or an SB3Config (sac, ddpg, sb3-ppo), built by learners.run_config."""
    from hppo_uav.learners.run_config import train_config

    return train_config(args.algo, args.scenario, args.seed, args.steps, args.set, args.config)


def run(args: argparse.Namespace) -> int:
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
        cfg = config_from_args(args)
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
