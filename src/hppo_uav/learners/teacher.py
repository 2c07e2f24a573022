"""A planner teacher for flat PPO: behaviour cloning, DAgger, a critic warm-up, then PPO from the clone.

The full-knowledge planner (``controllers/planner.py``) labels states on TRAINING layouts only (32-bit
layout seeds spawned from the run seed, disjoint from the test and validation seeds of
``hppo_uav.evaluation``). The pipeline, each piece written to ``RUN/teacher/`` as it finishes:

1. **The planner's flights.** On each layout the planner plans once from the start and the plan is
   flown; every state is recorded with the plan's action there (``labels-0.npz``).
2. **Behaviour cloning.** The student's actor (the same ``ActorCritic`` as flat PPO, so its policy
   file is a flat PPO policy file) regresses the planner's actions (mean squared error on the
   Gaussian's mean; the normaliser is set from the labelled observations) (``student-0``).
3. **DAgger** (Ross, Gordon and Bagnell 2011), ``dagger_rounds`` times: each episode is the
   planner's with probability beta (halved each round), else the student's, and every
   ``label_every``-th state the student visits is relabelled by the planner replanning from that
   state (its first search, ``relabel_expansions``); the labels are aggregated and the student
   trained further on all of them (``labels-R.npz``, ``student-R``).
4. **Critic warm-up.** The student flies with PPO's sampling noise and its critic alone regresses
   the GAE returns, so the first PPO updates see meaningful advantages (``warm``).
5. **PPO fine-tuning** from the warmed network: the one PPO core (``learners/train.Trainer``) in the
   run folder itself, resumable from its checkpoint like any run.

Every env step flown counts against the run's budget: the planner's flights, the DAgger flights and
the warm-up's; the fine-tuning gets what is left (``teacher/progress.json`` keeps each stage's steps
and wall-clock). The planner's own search (its internal motions) is compute, not env steps.

Labels are arrays in ``.npz`` files, read with ``allow_pickle=False``; the student files are
safetensors + JSON pairs (``learners/checkpoint.py``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from hppo_uav.errors import UserError
from hppo_uav.files import atomic_path, write_atomic
from hppo_uav.learners.checkpoint import load_pair, save_pair
from hppo_uav.learners.train import TrainConfig, Trainer
from hppo_uav.settings import coerce as _coerce
from hppo_uav.threads import torch_threads

TEACHERS = ("planner",)
"""The teachers ``hppo-uav train --teacher`` takes."""
HPPO_LEVELS = ("both", "high")
"""What ``teacher.hppo_levels`` takes: the H-PPO levels that are cloned."""


@dataclass
class TeacherConfig:
    """Settings of the teacher pipeline (``--set teacher.NAME=VALUE``); saved as ``teacher/teacher.json``."""

    teacher: str = "planner"
    """Who labels: planner (the full-knowledge hybrid A*, controllers/planner.py)."""
    label_steps: int = 30_000
    """Env steps of the planner's own flights (each layout planned once from the start, the plan flown)."""
    dagger_rounds: int = 2
    """DAgger rounds after the first cloning (0: behaviour cloning only)."""
    dagger_steps: int = 20_000
    """Env steps the (mixed) student flies in each DAgger round."""
    beta: float = 0.5
    """Probability that a DAgger episode is the planner's flight instead of the student's, first round."""
    beta_decay: float = 0.5
    """beta is multiplied by this after each round."""
    label_every: int = 4
    """In a student's DAgger flight, every this many states are relabelled by the planner (a replan each)."""
    relabel_expansions: int = 2_000
    """Expansion budget of a DAgger replan (the planner's first search only; 0: the full planner with its
    three searches). A replan from a student's state near a threat can take seconds at full budget."""
    bc_epochs: int = 5
    """Passes over the aggregated labels after each round."""
    bc_learning_rate: float = 1e-3
    """Adam step size of the cloning."""
    bc_batch: int = 256
    """Minibatch of the cloning."""
    warmup_steps: int = 8_192
    """Env steps of the critic warm-up (whole rollouts of num_envs x num_steps; 0: none)."""
    warmup_epochs: int = 10
    """Passes of the critic's regression over each warm-up rollout."""
    workers: int = 2
    """Processes that fly and label (at most 2 on this machine)."""
    margin_m: float = 0.0
    """The planner plans as if every threat were this much larger (a teacher that keeps clear of what the
    student's rays may miss); where that finds no plan, with the true threats (0: the true threats only)."""
    hppo_levels: str = "both"
    """H-PPO only: which levels are cloned from the planner's flights. both: the high level to the
    planner's position ``interval`` steps ahead and the low level to its actions; high: the high level
    only, the low level starting untrained as in H-PPO without a teacher."""

    def check(self) -> None:
        def fail(why: str):
            raise UserError(f"teacher.{why}")

        if self.teacher not in TEACHERS:
            fail(f"teacher must be one of {', '.join(TEACHERS)}, got {self.teacher!r}")
        for name in ("label_steps", "bc_epochs", "bc_batch", "label_every", "workers"):
            if int(getattr(self, name)) < 1:
                fail(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("dagger_rounds", "dagger_steps", "warmup_steps", "warmup_epochs", "relabel_expansions"):
            if int(getattr(self, name)) < 0:
                fail(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("beta", "beta_decay"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                fail(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            fail(f"margin_m must be a finite number >= 0, got {self.margin_m}")
        if not self.bc_learning_rate > 0:
            fail(f"bc_learning_rate must be > 0, got {self.bc_learning_rate}")
        if self.hppo_levels not in HPPO_LEVELS:
            fail(f"hppo_levels must be one of {', '.join(HPPO_LEVELS)}, got {self.hppo_levels!r}")

    def flown_steps(self, batch_steps: int) -> int:
        """Env steps the pipeline flies before the fine-tuning (the warm-up in whole rollouts)."""
        warm = math.ceil(self.warmup_steps / batch_steps) * batch_steps if self.warmup_steps else 0
        return self.label_steps + self.dagger_rounds * self.dagger_steps + warm

    @classmethod
    def from_sets(cls, sets: dict[str, Any]) -> TeacherConfig:
        default = cls()
        known = {f.name for f in dataclasses.fields(cls)}
        kwargs = {}
        for name, value in sets.items():
            if name not in known:
                raise UserError(f"teacher: unknown setting {name!r} (known: {', '.join(sorted(known))})")
            kwargs[name] = _coerce(value, getattr(default, name), f"teacher.{name}")
        cfg = cls(**kwargs)
        cfg.check()
        return cfg


# -- flying and labelling (in worker processes) ------------------------------------------------------
def layout_seeds(run_seed: int, stage: int, worker: int, count: int) -> list[int]:
    """Training layouts of one stage's worker: 32-bit seeds spawned from the run seed (never a test
    or validation seed, which start at 2^32), distinct from the fine-tuning envs' (which use
    ``SeedSequence(run_seed)`` directly)."""
    seq = np.random.SeedSequence([run_seed, 0x7EAC, stage, worker])
    return [int(s) for s in seq.generate_state(count)]


def plan_with_margin(planner, single, margin_m: float):
    """The planner's plan from a single env's state (``Planner.plan_env``), every threat grown by
    ``margin_m`` first; where that finds none, the plan around the true threats."""
    if margin_m > 0:
        plan = planner.plan_env(single, margin_m)
        if plan.found:
            return plan
    return planner.plan_env(single)


def fly_and_label(job: dict[str, Any]) -> dict[str, Any]:
    """Fly ``job["steps"]`` env steps on the job's layouts and label states with the planner.

    Each episode is the planner's with probability ``beta`` (always, without a student): planned once
    from the start (threats grown by ``margin_m``, ``plan_with_margin``), the plan flown and every
    state labelled with its action; a layout without a plan is skipped (no step flown). Otherwise the
    student (a policy file, its deterministic action) flies it, and every ``label_every``-th state
    it visits is labelled with the first action of a replan from there: DAgger's mixture at the level
    of episodes. The replans use the planner's first search with a budget of ``relabel_expansions``
    (0: the full planner); a state without a plan gets no label. Returns the observations, the
    labels, each label's episode, and counts (steps, plans, episodes, arrivals, unplanned)."""
    from hppo_uav.controllers.planner import Planner, PlannerConfig
    from hppo_uav.envs.vector import ManeuverVectorEnv
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.threads import limit_threads

    limit_threads(1)
    env = ManeuverVectorEnv(1, job["scenario"], autoreset_mode=AutoresetMode.DISABLED, **job["world"])
    arena = env.scenario.arena
    planner = Planner(env.config, (arena.length_m, arena.width_m))
    budget = int(job.get("relabel_expansions", 0))
    # The relabelling search: the planner's first (time-free, near-optimal) search with its own budget.
    relabeller = (Planner(env.config, (arena.length_m, arena.width_m),
                          PlannerConfig(searches=((1.5, budget, False, 10.0),))) if budget else planner)
    student = TrainedPolicy.load(job["student"]) if job["student"] else None
    rng = np.random.default_rng(job["seeds"][0])
    beta, every = float(job["beta"]), int(job["label_every"])
    margin = float(job.get("margin_m", 0.0))
    single = SimpleNamespace(batch=env)
    obs_rows: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    episode_of: list[int] = []
    steps = plans = episodes = arrivals = unplanned = 0
    t0 = time.perf_counter()

    def record(action: np.ndarray) -> None:
        obs_rows.append(obs[0].copy())
        labels.append(action)
        episode_of.append(episodes - 1)

    for seed in job["seeds"]:
        if steps >= job["steps"]:
            break
        obs, _ = env.reset(seed=[seed])
        teacher_flies = student is None or rng.random() < beta
        if teacher_flies:  # the planner's episode: one plan, flown, every state labelled
            plan = plan_with_margin(planner, single, margin)
            plans += 1
            if not plan.found:
                unplanned += 1
                continue
            flight = iter(plan.actions)
        else:
            student.reset()
        episodes += 1
        t, done = 0, False
        while not done and steps < job["steps"]:
            if teacher_flies:
                action = next(flight, np.zeros(2))
                record(action)
            else:
                if t % every == 0:
                    relabel = plan_with_margin(relabeller, single, margin)
                    plans += 1
                    if relabel.found:
                        record(relabel.actions[0])
                action = student(obs)[0]
            obs, _, term, trunc, info = env.step(np.asarray(action, np.float64)[None])
            steps += 1
            t += 1
            done = bool(term[0] or trunc[0])
            arrivals += int(done and bool(info["is_success"][0]))
    obs_dim = env.single_observation_space.shape[0]
    return {"obs": np.array(obs_rows, np.float32).reshape(-1, obs_dim),
            "actions": np.array(labels, np.float32).reshape(-1, 2), "episode": np.array(episode_of, np.int64),
            "steps": steps, "plans": plans, "episodes": episodes, "arrivals": arrivals, "unplanned": unplanned,
            "wall_s": time.perf_counter() - t0}


def label_stage(cfg: TrainConfig, teacher: TeacherConfig, stage: int, steps: int, student: Path | None,
                beta: float) -> dict[str, Any]:
    """One stage's flights split over ``teacher.workers`` processes; the parts joined."""
    workers = max(1, min(teacher.workers, 2))
    share = [steps // workers + (w < steps % workers) for w in range(workers)]
    jobs = [{"scenario": cfg.scenario, "world": cfg.world, "steps": share[w], "beta": beta,
             "label_every": teacher.label_every, "margin_m": teacher.margin_m,
             "relabel_expansions": teacher.relabel_expansions,
             "student": str(student) if student else None,
             # more layouts than can be flown: a flight is at least one step
             "seeds": layout_seeds(cfg.seed, stage, w, max(1, share[w]))} for w in range(workers)]
    if workers == 1:
        parts = [fly_and_label(jobs[0])]
    else:
        import multiprocessing

        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            parts = list(pool.map(fly_and_label, jobs))
    first = np.cumsum([0] + [p["episodes"] for p in parts])
    out: dict[str, Any] = {"obs": np.concatenate([p["obs"] for p in parts]),
                           "actions": np.concatenate([p["actions"] for p in parts]),
                           "episode": np.concatenate([p["episode"] + first[w] for w, p in enumerate(parts)])}
    for key in ("steps", "plans", "episodes", "arrivals", "unplanned"):
        out[key] = int(sum(p[key] for p in parts))
    out["wall_s"] = max(p["wall_s"] for p in parts)
    return out


def save_labels(path: Path, part: dict[str, Any]) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, obs=part["obs"], actions=part["actions"], episode=part["episode"],
                 counts=np.array([part[k] for k in ("steps", "plans", "episodes", "arrivals", "unplanned")],
                                 np.int64))


def load_labels(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(observations, the planner's actions, each row's episode number) of a stage's labels."""
    with np.load(path, allow_pickle=False) as data:
        return data["obs"], data["actions"], data["episode"]


def hierarchy_labels(obs: np.ndarray, actions: np.ndarray, episode: np.ndarray, geometry,
                     interval: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """H-PPO's labels from the planner's own flights (every state of each flight, in order).

    The high level at every state: the action whose sub-goal is where the planner is ``interval``
    steps later (the target, where its flight ends sooner). The low level: each flight cut into
    intervals of ``interval`` steps from its start, as the deployed policy opens them; at step k
    of an interval its view of the interval's sub-goal (the planner's position at the interval's
    end) and the planner's action. Returns (high obs, high actions, low obs, low actions)."""
    pos, _, _, target = geometry.state(obs)
    n = len(obs)
    idx = np.arange(n)
    start = np.r_[0, np.flatnonzero(np.diff(episode)) + 1]
    first = np.repeat(start, np.diff(np.r_[start, n]))
    last = np.repeat(np.r_[start[1:], n] - 1, np.diff(np.r_[start, n]))
    # where the planner is `interval` steps ahead (the target once its flight has ended)
    ahead = idx + interval
    goal_high = np.where((ahead <= last)[:, None], pos[np.minimum(ahead, n - 1)], target)
    k = (idx - first) % interval
    end = idx - k + interval
    goal_low = np.where((end <= last)[:, None], pos[np.minimum(end, n - 1)], target)
    high_act = geometry.action_for(obs, goal_high)
    return obs, high_act, geometry.low_obs(obs, goal_low, k), actions


# -- learning (in the main process) ----------------------------------------------------------------
def clone(model, obs: np.ndarray, actions: np.ndarray, teacher: TeacherConfig, seed: int,
          set_normaliser: bool) -> float:
    """Behaviour cloning of ``model``'s actor (an ``ActorCritic``): the Gaussian's mean regresses the
    labels by mean squared error for ``teacher.bc_epochs`` passes. ``set_normaliser``: first set the
    observation normaliser to the labels' mean and variance. Returns the last epoch's mean loss."""
    x = torch.as_tensor(obs, dtype=torch.float32)
    y = torch.as_tensor(actions, dtype=torch.float32)
    if set_normaliser and model.norm_obs:
        rms = model.obs_rms
        rms.mean.copy_(x.double().mean(0))
        rms.var.copy_(x.double().var(0, unbiased=False))
        rms.count.fill_(float(len(x)))
    with torch.no_grad():
        xn = model.normalize(x)
    params = list(model.actor.parameters())
    opt = torch.optim.Adam(params, lr=teacher.bc_learning_rate)
    gen = torch.Generator().manual_seed(seed)
    n, b = len(xn), teacher.bc_batch
    loss_sum = math.nan
    for _ in range(teacher.bc_epochs):
        perm = torch.randperm(n, generator=gen)
        loss_sum, batches = 0.0, 0
        for start in range(0, n, b):
            idx = perm[start:start + b]
            mean, _ = model.mean_and_log_std(xn[idx])
            loss = (mean - y[idx]).square().mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            loss_sum += loss.item()
            batches += 1
        loss_sum /= max(batches, 1)
    return loss_sum


def warm_critic(trainer: Trainer, teacher: TeacherConfig, seed: int) -> dict[str, float]:
    """Fly the student with PPO's sampling noise in a fresh batch of training layouts and fit its
    critic alone to the GAE returns of each rollout (the buffer and the GAE of the PPO core)."""
    from hppo_uav.envs.vector import ManeuverVectorEnv

    cfg, ppo = trainer.cfg, trainer.low
    n, t = cfg.num_envs, cfg.num_steps
    rollouts = math.ceil(teacher.warmup_steps / (n * t))
    env = ManeuverVectorEnv(n, cfg.scenario, autoreset_mode=AutoresetMode.SAME_STEP, **cfg.world)
    obs, _ = env.reset(seed=layout_seeds(cfg.seed, 1000, 0, n))
    buf = ppo.buffer
    everyone = np.arange(n)
    opt = torch.optim.Adam(ppo.model.critic.parameters(), lr=cfg.low.learning_rate)
    gen = torch.Generator().manual_seed(seed)
    loss = math.nan
    for _ in range(rollouts):
        for _ in range(t):
            xn, action, logp, value = ppo.act(obs, update_stats=False)
            buf.add(everyone, xn, action, logp, value)
            obs, reward, _term, trunc, info = env.step(np.clip(action, -1.0, 1.0))
            r = reward.astype(np.float64) * cfg.reward_scale
            if trunc.any():
                final = np.stack([info["final_obs"][i] for i in np.flatnonzero(trunc)])
                r[trunc] += cfg.low.gamma * ppo.value(final)
            buf.finish(everyone, r, cfg.low.gamma, _term | trunc)
        _, ret = buf.advantages(ppo.value(obs), cfg.low.gae_lambda)
        mask = buf.valid_mask()
        x = torch.as_tensor(buf.obs[mask])
        y = torch.as_tensor(ret[mask])
        buf.clear()
        for _ in range(teacher.warmup_epochs):
            perm = torch.randperm(len(x), generator=gen)
            for start in range(0, len(x), 256):
                idx = perm[start:start + 256]
                loss_t = 0.5 * (ppo.model.value(x[idx]) - y[idx]).square().mean()
                opt.zero_grad(set_to_none=True)
                loss_t.backward()
                opt.step()
                loss = loss_t.item()
    env.close()
    return {"value_loss": loss, "steps": rollouts * n * t}


# -- the pipeline ----------------------------------------------------------------------------------
def _levels(trainer: Trainer):
    return [(name, learner) for name, learner in (("low", trainer.low), ("high", trainer.high)) if learner is not None]


def _student_tensors(trainer: Trainer) -> dict[str, torch.Tensor]:
    """Every level's whole network (actor, critic, normaliser), under ``low.model.`` / ``high.model.``."""
    return {f"{name}.model.{k}": v.detach().clone() for name, learner in _levels(trainer)
            for k, v in learner.model.state_dict().items()}


def _load_student(trainer: Trainer, base: Path) -> None:
    tensors, _ = load_pair(base)
    for name, learner in _levels(trainer):
        prefix = f"{name}.model."
        learner.model.load_state_dict({k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)},
                                      strict=True)


class TeacherRun:
    """The whole pipeline in one run folder; ``run`` skips every stage whose file is on disk."""

    def __init__(self, cfg: TrainConfig, teacher: TeacherConfig, out: Path) -> None:
        if cfg.env_id is not None:
            raise UserError("--teacher trains on the UAV world, not on a Gymnasium task (env_id)")
        if cfg.low.recurrent != "none":
            raise UserError(f"--teacher clones a feed-forward policy; low.recurrent={cfg.low.recurrent} is not "
                            "supported with it")
        if cfg.curriculum:
            raise UserError("--teacher labels the run's own scenario; it does not follow a curriculum "
                            "(drop --set curriculum=...)")
        if cfg.low.critic_threats:
            raise UserError("--teacher warms a critic that sees the observation only; drop --set low.critic_threats")
        teacher.check()
        self.hier = cfg.algo == "hppo"
        if not self.hier and teacher.hppo_levels != "both":
            raise UserError(f"teacher.hppo_levels={teacher.hppo_levels} is for --algo hppo; flat PPO has one level")
        if self.hier and (teacher.dagger_rounds or teacher.warmup_steps):
            # H-PPO is cloned from the planner's flights alone (docs/teacher.md says why)
            teacher = dataclasses.replace(teacher, dagger_rounds=0, warmup_steps=0)
        self.teacher = teacher
        self.total = cfg.total_steps
        flown = teacher.flown_steps(cfg.batch_steps)
        left = cfg.total_steps - flown
        if left < cfg.batch_steps:
            raise UserError(f"--steps {cfg.total_steps:,}: the teacher flies {flown:,} env steps before PPO "
                            f"(label_steps + dagger_rounds x dagger_steps + warmup_steps), leaving less than one "
                            f"PPO batch ({cfg.batch_steps:,}); raise --steps or lower the teacher's steps")
        self.cfg = dataclasses.replace(cfg, total_steps=left)
        self.out = out
        self.dir = out / "teacher"

    def _progress(self) -> dict[str, Any]:
        path = self.dir / "progress.json"
        return json.loads(path.read_text()) if path.is_file() else {"stages": {}}

    def _record(self, progress: dict[str, Any], stage: str, values: dict[str, Any]) -> None:
        progress["stages"][stage] = values
        progress["flown_steps"] = sum(int(v.get("steps", 0)) for v in progress["stages"].values())
        write_atomic(self.dir / "progress.json", json.dumps(progress, indent=1) + "\n")

    def write_settings(self) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        data = {"teacher": dataclasses.asdict(self.teacher), "train": self.cfg.to_dict(), "total_steps": self.total}
        write_atomic(self.dir / "teacher.json", json.dumps(data, indent=1) + "\n")
        # The fine-tuning's settings, so that `train --resume DIR` finds a run folder from the start.
        write_atomic(self.out / "config.json", json.dumps(self.cfg.to_dict(), indent=1) + "\n")

    @classmethod
    def from_folder(cls, out: Path) -> TeacherRun:
        path = out / "teacher" / "teacher.json"
        try:
            data = json.loads(path.read_text())
            teacher = TeacherConfig.from_sets(data["teacher"])
            cfg = TrainConfig.from_dict(data["train"], f"{path}: train")
            cfg = dataclasses.replace(cfg, total_steps=int(data["total_steps"]))
        except (OSError, json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
            raise UserError(f"{path}: not a teacher run's settings ({exc.__class__.__name__})") from None
        return cls(cfg, teacher, out)

    def run(self, say: Callable[[str], None], progress: Callable | None = None,
            make_bar: Callable | None = None, fresh: bool = True) -> dict[str, float]:
        """Every stage in turn, then PPO; ``say`` reports each stage in a line; ``make_bar(title,
        total, completed)`` gives the fine-tuning's progress callback as a context. ``fresh``: a
        new run (the stages' files are removed first); else finished stages are skipped and the
        fine-tuning resumes from its checkpoint if it has one."""
        if fresh:  # nothing of an earlier run in this folder (--force) may be resumed later
            import shutil

            shutil.rmtree(self.dir, ignore_errors=True)
            for name in ("checkpoint.json", "checkpoint.safetensors", "policy.json", "policy.safetensors"):
                (self.out / name).unlink(missing_ok=True)
        self.write_settings()
        cfg = self.cfg
        resume = not fresh and (self.out / "checkpoint.json").exists()
        trainer = Trainer(cfg, self.out, resume=resume)
        prog = self._progress()
        if not resume:
            self._teach(trainer, prog, say)
        else:
            say("teacher: stages done; resuming PPO from its checkpoint")
        title = f"{cfg.algo} from the planner's clone on {cfg.scenario}"
        if make_bar is None:
            row = trainer.run(progress)
        else:
            with make_bar(title, cfg.iterations * cfg.batch_steps, trainer.global_step) as bar:
                row = trainer.run(bar)
        flown = int(prog.get("flown_steps", 0))
        self._stamp_policy(prog, trainer.global_step)
        row = dict(row)
        row["teacher_steps"] = flown
        row["env_steps"] = flown + trainer.global_step
        return row

    def _teach(self, trainer: Trainer, prog: dict[str, Any], say: Callable[[str], None]) -> None:
        """The stages before PPO. The cloning and the warm-up run on ``rollout_threads`` torch threads
        (one by default): on this shared, loaded 2-core machine a flat cloning on 30,000 labels took
        290-320 s on torch's two threads, waiting at every barrier for a core another process holds;
        H-PPO's, of both levels on as many labels, 38 s on one."""
        cfg, teacher, d = self.cfg, self.teacher, self.dir
        obs_parts: list[np.ndarray] = []
        act_parts: list[np.ndarray] = []
        beta = teacher.beta
        for r in range(teacher.dagger_rounds + 1):
            labels, student = d / f"labels-{r}.npz", d / f"student-{r}"
            if not labels.is_file():
                t0 = time.perf_counter()
                prev = d / f"student-{r - 1}-policy" if r else None
                steps = teacher.label_steps if r == 0 else teacher.dagger_steps
                part = label_stage(cfg, teacher, r, steps, prev, beta if r else 1.0)
                save_labels(labels, part)
                self._record(prog, f"labels-{r}", {k: part[k] for k in ("steps", "plans", "episodes", "arrivals",
                                                                        "unplanned")}
                             | {"labels": len(part["actions"]), "beta": beta if r else 1.0,
                                "wall_s": round(time.perf_counter() - t0, 1)})
                say(f"teacher: {'planner flights' if r == 0 else f'DAgger round {r} (beta {beta:g})'}: "
                    f"{part['steps']:,} env steps, {part['plans']:,} plans, {len(part['actions']):,} labels, "
                    f"{part['arrivals']}/{part['episodes']} arrived ({time.perf_counter() - t0:.0f} s)")
            o, a, e = load_labels(labels)
            obs_parts.append(o)
            act_parts.append(a)
            if r:
                beta *= teacher.beta_decay
            if (student.with_suffix(".json")).is_file():
                _load_student(trainer, student)
                continue
            t0 = time.perf_counter()
            if self.hier:
                assert trainer.high is not None
                ho, ha, lo, la = hierarchy_labels(o, a, e, trainer.geometry, cfg.subgoals.interval)
                with torch_threads(cfg.rollout_threads):
                    high_loss = clone(trainer.high.model, ho, ha, teacher, cfg.seed + 100, set_normaliser=True)
                say(f"teacher: high level cloned on {len(ha):,} waypoints, loss {high_loss:.4f}")
                x, y = lo, la  # H-PPO: the planner's flights only (no DAgger round)
            else:
                x, y = np.concatenate(obs_parts), np.concatenate(act_parts)
            if teacher.hppo_levels == "high":  # H-PPO only (checked above)
                loss = high_loss  # the low level stays as H-PPO starts it
            else:
                with torch_threads(cfg.rollout_threads):
                    loss = clone(trainer.low.model, x, y, teacher, cfg.seed + r, set_normaliser=r == 0)
            save_pair(student, _student_tensors(trainer), {"kind": "teacher-student", "round": r})
            # The student as a flat PPO policy file, which the next DAgger round's workers fly.
            trainer.save_policy(d / f"student-{r}-policy")
            self._record(prog, f"clone-{r}", {"steps": 0, "loss": loss, "samples": int(sum(map(len, act_parts))),
                                              "wall_s": round(time.perf_counter() - t0, 1)})
            say(f"teacher: cloned on {sum(map(len, act_parts)):,} labels, loss {loss:.4f} "
                f"({time.perf_counter() - t0:.0f} s)")
        if teacher.warmup_steps and not (d / "warm.json").is_file():
            t0 = time.perf_counter()
            with torch_threads(cfg.rollout_threads):
                warm = warm_critic(trainer, teacher, cfg.seed)
            save_pair(d / "warm", _student_tensors(trainer), {"kind": "teacher-warm"})
            self._record(prog, "warmup", warm | {"wall_s": round(time.perf_counter() - t0, 1)})
            say(f"teacher: critic warmed on {warm['steps']:,} env steps, value loss {warm['value_loss']:.3f}")
        elif teacher.warmup_steps:
            _load_student(trainer, d / "warm")

    def _stamp_policy(self, prog: dict[str, Any], ppo_steps: int) -> None:
        """The run's policy file says what made it: every env step, the teacher's among them."""
        base = self.out / "policy"
        tensors, meta = load_pair(base)
        flown = int(prog.get("flown_steps", 0))
        meta["teacher"] = {"teacher": self.teacher.teacher, "teacher_steps": flown, "ppo_steps": ppo_steps,
                           "settings": dataclasses.asdict(self.teacher)}
        meta["global_step"] = flown + ppo_steps
        save_pair(base, tensors, meta)
