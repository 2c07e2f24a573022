"""Time to solution: wall-clock seconds of training until a learner first reaches a success rate.

    python benchmarks/bench_time_to_success.py [--algos ppo hppo sac] [--scenario paper-5] [--target 0.8]
        [--every 40960] [--episodes 200] [--max-steps N] [--seed 0] [--threads 1] [--set KEY=VALUE]
        [--json OUT.json] [--full] [--plot OUT.png] [--out DIR]
    python benchmarks/bench_time_to_success.py --plot OUT.png --from RESULTS.json [RESULTS.json ...]

Each learner trains with its defaults, on the schedule of a run of ``--max-steps`` steps (default:
the scenario's paper budget, 303,104 steps on paper-5 for our learners: the learning rate anneals
to zero over the run, so a longer budget is another schedule, not the same run continued).
``--set`` changes a setting of every learner that has it, e.g. ``low.update_epochs=4``;
``--set-ALGO`` only of that one. Every ``--every`` env steps its current policy is written and flown
on ``--episodes`` validation scenarios (seeds from
hppo_uav.evaluation.VALIDATION_SEED_BASE: drawn like the training layouts, never the test set); the
training clock stops while it is tested. The first evaluation at or above ``--target`` ends the
learner's run: it reports the training seconds and env steps to that point, and then flies that
policy on the 1,000 test scenarios as a check (a 200-episode estimate has a 95% interval of about
+-5.5 points at 80 %, and the first crossing of a noisy estimate is an optimistic read).

``--full`` trains every learner to the end of its budget instead of stopping at the first crossing:
the evaluations are then a learning curve (validation success against env steps and against
training seconds), the run's last policy is flown on the 1,000 test scenarios as well, and
``--plot`` draws every learner's curve on one figure, two panels; ``--from`` redraws it from the
JSON files of earlier runs (their learners merged, a later file winning). With ``--full`` the policy
with the best validation success (the earliest of ties) is flown on the test set too: a choice made
on the validation scenarios only, as a user picking a checkpoint would.

``--out DIR`` keeps each learner's run folder in ``DIR/ALGO`` (by default a temporary folder):
its policy at every evaluation (``snapshots/STEP.*``) and the evaluations so far (``evals.json``).
Run again with the same arguments, it resumes our learners from their last checkpoint, keeping
the evaluations made up to it (a learner whose results are complete is only reported again); SB3
learners cannot resume and refuse a folder with evaluations in it.

SB3 learners (sac, ddpg, sb3-ppo) train with ``model.learn`` in chunks of ``--every`` steps on the
project's batched world, exported by ``hppo_uav.learners.baselines.export_policy`` between chunks.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.evaluation import TEST_SEED_BASE, VALIDATION_SEED_BASE, evaluate
from hppo_uav.files import write_atomic
from hppo_uav.learners import SB3_ALGOS
from hppo_uav.learners.policy import TrainedPolicy
from hppo_uav.learners.run_config import PAPER_BUDGETS, train_config
from hppo_uav.learners.train import git_commit
from hppo_uav.threads import limit_threads


def _score(policy_base: Path, scenario: str, episodes: int, seed: int) -> float:
    policy = TrainedPolicy.load(policy_base)
    return evaluate(ManeuverEnv(scenario, config=policy.world), policy, episodes, seed=seed).success_rate


def _snapshot(folder: Path, step: int) -> Path:
    return folder / "snapshots" / f"{step:09d}"


def _save_evals(folder: Path, evals: list[dict]) -> None:
    write_atomic(folder / "evals.json", json.dumps(evals, indent=1) + "\n")


def _run_ours(cfg, folder: Path, args) -> dict:
    from hppo_uav.learners.train import Interrupted, Trainer

    resume = (folder / "checkpoint.json").exists()
    trainer = Trainer(cfg, folder, resume=resume)
    evals: list[dict] = []
    if resume and (folder / "evals.json").exists():  # those after the checkpoint are made again
        evals = [e for e in json.loads((folder / "evals.json").read_text()) if e["step"] <= trainer.global_step]
    hit = next((e for e in evals if e["success"] >= args.target), None)
    state = {"train_s": evals[-1]["train_s"] if evals else 0.0, "t0": time.perf_counter(),
             "next": (len(evals) + 1) * args.every, "hit": hit}
    if resume:
        print(f"  {cfg.algo}: resumed at {trainer.global_step:,} steps, {len(evals)} evaluations kept", flush=True)
    if hit is not None and not args.full:
        return {"evals": evals, "reached": hit}

    class _Reached(Exception):
        pass

    def progress(step: int, row: dict) -> None:
        if step < state["next"] and step < cfg.total_steps:
            return
        state["train_s"] += time.perf_counter() - state["t0"]
        state["next"] += args.every
        trainer.save_policy(_snapshot(folder, step))
        rate = _score(_snapshot(folder, step), cfg.scenario, args.episodes, VALIDATION_SEED_BASE)
        evals.append({"step": step, "train_s": round(state["train_s"], 2), "success": rate})
        _save_evals(folder, evals)
        print(f"  {cfg.algo}: {step:>9,} steps, {state['train_s']:7.1f} s training: validation success "
              f"{100 * rate:.1f} %", flush=True)
        state["t0"] = time.perf_counter()
        if rate >= args.target and state["hit"] is None:
            state["hit"] = evals[-1]
            if not args.full:
                raise _Reached

    if trainer.iteration < cfg.iterations:
        try:
            trainer.run(progress)
        except _Reached:
            pass
        except Interrupted as exc:  # SIGINT/SIGTERM: the checkpoint is saved, the evaluations so far too
            raise SystemExit(f"bench_time_to_success: {exc}; run the same command again to go on"
                             + ("" if args.out else " (with --out DIR, to keep the run)")) from None
    return {"evals": evals, "reached": state["hit"]}


def _run_sb3(cfg, folder: Path, args) -> dict:
    from hppo_uav.learners.baselines import export_policy, make_env, make_model

    if (folder / "evals.json").exists():
        raise SystemExit(f"bench_time_to_success: {folder} holds evaluations of an earlier run and SB3 learners "
                         "cannot resume; remove it or choose another --out")
    env, venv = make_env(cfg)
    model = make_model(cfg, env)
    if cfg.algo == "sb3-ppo" and cfg.anneal_lr:
        # learn() in chunks would restart SB3's progress at each chunk, annealing the rate to zero in every
        # one; anneal it over the whole budget instead, as one train run does (held at zero past the budget,
        # where one run's last rollout takes SB3's rate slightly below zero).
        model.lr_schedule = lambda _: cfg.learning_rate * max(0.0, 1.0 - model.num_timesteps / cfg.total_steps)
    evals: list[dict] = []
    train_s, hit = 0.0, None
    while model.num_timesteps < cfg.total_steps:
        t0 = time.perf_counter()
        model.learn(total_timesteps=args.every, reset_num_timesteps=False)
        train_s += time.perf_counter() - t0
        snap = _snapshot(folder, int(model.num_timesteps))
        export_policy(snap, cfg, model, env, venv, model.num_timesteps)
        rate = _score(snap, cfg.scenario, args.episodes, VALIDATION_SEED_BASE)
        evals.append({"step": int(model.num_timesteps), "train_s": round(train_s, 2), "success": rate})
        _save_evals(folder, evals)
        print(f"  {cfg.algo}: {model.num_timesteps:>9,} steps, {train_s:7.1f} s training: validation success "
              f"{100 * rate:.1f} %", flush=True)
        if rate >= args.target and hit is None:
            hit = evals[-1]
            if not args.full:
                break
    env.close()
    return {"evals": evals, "reached": hit}


def plot_curves(results: dict, scenario: str, out: Path, target: float) -> None:
    """Validation success against env steps (left) and training seconds (right), one line per learner."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for algo, r in results.items():
        ev = r["evals"]
        if not ev:
            continue
        for ax, key in zip(axes, ("step", "train_s"), strict=True):
            ax.plot([e[key] for e in ev], [100 * e["success"] for e in ev], marker="o", ms=3, label=algo)
    for ax, xlabel in zip(axes, ("env steps", "training seconds (this machine, 1 thread)"), strict=True):
        ax.axhline(100 * target, color="grey", lw=0.8, ls="--")
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("validation success % (200 scenarios)")
    axes[0].legend(loc="best")  # where it covers the fewest points
    fig.suptitle(f"{scenario}: learning curves")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algos", nargs="+", default=["ppo", "hppo"])
    p.add_argument("--scenario", default="paper-5")
    p.add_argument("--target", type=float, default=0.8)
    p.add_argument("--every", type=int, default=40_960, help="env steps between evaluations")
    p.add_argument("--episodes", type=int, default=200, help="validation scenarios per evaluation")
    p.add_argument("--max-steps", type=int, default=None, help="the run's budget (default: the paper's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch and numba threads (default 1)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    for algo in ("ppo", "hppo", "sac", "ddpg", "sb3-ppo"):
        p.add_argument(f"--set-{algo}", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", default=None, help="also write the results here")
    p.add_argument("--full", action="store_true", help="train to the end of the budget (a learning curve)")
    p.add_argument("--plot", default=None, help="draw the learning curves into this PNG")
    p.add_argument("--out", default=None, help="keep the run folders here (DIR/ALGO), and resume from them")
    p.add_argument("--from", dest="from_json", nargs="+", default=None, metavar="RESULTS.json",
                   help="with --plot: only redraw from these result files")
    args = p.parse_args()
    if args.from_json:
        if not args.plot:
            p.error("--from needs --plot")
        merged: dict = {}
        for f in args.from_json:
            try:
                loaded = json.loads(Path(f).read_text())
            except (OSError, ValueError) as e:
                p.exit(2, f"bench_time_to_success: cannot read {f}: {e}\n")
            stem = Path(f).stem
            for algo, r in loaded.items():  # a file named ALGO-WHAT.json is labelled "ALGO (WHAT)"
                tail = stem.removeprefix(f"{algo}-")
                merged[algo if stem == algo or tail == stem else f"{algo} ({tail})"] = r
        plot_curves(merged, args.scenario, Path(args.plot), args.target)
        return
    limit_threads(args.threads)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for algo in args.algos:
            sets = [*args.set, *getattr(args, f"set_{algo.replace('-', '_')}"), f"torch_threads={args.threads}"]
            steps = args.max_steps or PAPER_BUDGETS.get(args.scenario, 300_000)
            cfg = train_config(algo, args.scenario, args.seed, steps, sets)
            folder = Path(args.out or tmp) / algo
            _snapshot(folder, 0).parent.mkdir(parents=True, exist_ok=True)  # folder/snapshots
            done = folder / "results.json"
            if done.exists():  # complete: flown on the test set already
                results[algo] = json.loads(done.read_text())
                continue
            print(f"{algo}: training on {args.scenario}, tested every {args.every:,} steps on {args.episodes} "
                  f"validation scenarios", flush=True)
            r = (_run_sb3 if algo in SB3_ALGOS else _run_ours)(cfg, folder, args)
            if r["reached"] is not None:
                r["test_success"] = _score(_snapshot(folder, r["reached"]["step"]), args.scenario, 1000,
                                           TEST_SEED_BASE)
            if args.full and r["evals"]:  # the run's last policy and its best on validation, on the test set too
                r["final_test_success"] = _score(_snapshot(folder, r["evals"][-1]["step"]), args.scenario, 1000,
                                                 TEST_SEED_BASE)
                best = max(r["evals"], key=lambda e: e["success"])  # the earliest of ties
                r["best"] = best
                r["best_test_success"] = (r["final_test_success"] if best is r["evals"][-1] else
                                          _score(_snapshot(folder, best["step"]), args.scenario, 1000,
                                                 TEST_SEED_BASE))
            r["settings"] = sets
            r["commit"] = git_commit()
            results[algo] = r
            if args.out:
                write_atomic(done, json.dumps(r, indent=1) + "\n")
    print(f"\n{platform.node()}, {args.scenario}, target {100 * args.target:.0f} % on {args.episodes} validation "
          f"scenarios every {args.every:,} steps, {args.threads} thread(s)\n")
    final = (" | last policy on the 1,000 test scenarios % | best on validation (at steps): on the 1,000 test "
             "scenarios %") if args.full else ""
    print("| learner | reached | env steps | training s | validation success % | that policy on the 1,000 test "
          f"scenarios %{final} |")
    print("|---|---|---|---|---|---|" + ("---|---|" if args.full else ""))
    for algo, r in results.items():
        hit = r["reached"]
        tail = ""
        if args.full:
            tail = " | |"
            if "final_test_success" in r:
                b = r.get("best")
                best_cell = (f"{100 * b['success']:.1f} ({b['step']:,}): {100 * r['best_test_success']:.1f}"
                             if b else "")
                tail = f" {100 * r['final_test_success']:.1f} | {best_cell} |"
        if hit is None:
            last = r["evals"][-1] if r["evals"] else {"step": 0, "train_s": 0.0, "success": float("nan")}
            best = f"best {100 * max(e['success'] for e in r['evals']):.1f} %" if r["evals"] else "no evaluation"
            print(f"| {algo} | no ({best}) | {last['step']:,} | {last['train_s']:.0f} | | |{tail}")
        else:
            print(f"| {algo} | yes | {hit['step']:,} | {hit['train_s']:.0f} | {100 * hit['success']:.1f} | "
                  f"{100 * r['test_success']:.1f} |{tail}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    if args.plot:
        plot_curves(results, args.scenario, Path(args.plot), args.target)


if __name__ == "__main__":
    main()
