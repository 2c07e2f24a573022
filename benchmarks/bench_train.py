"""Training throughput against Stable-Baselines3, the update against the matmul limit, decision latency.

    python benchmarks/bench_train.py [--rounds 5] [--iterations 3] [--threads N] [--scenario paper-15]
        [--envs N --steps T] [--json OUT.json]

Contenders, all with the default TrainConfig's settings on paper-15: 32 envs x 128 steps per
iteration (or --envs x --steps, for every contender), 10 epochs x 4 minibatches of 1,024 (SB3:
n_epochs and batch_size set to the same), 3 x 256 ReLU actor and critic, the same learning rate,
clip (policy; value clipping as the default, now off), the initial log-std, GAE, gradient clipping,
observation normalisation:

1. our flat PPO and our H-PPO (3 x 256 low level plus the 3 x 64 high level), through
   ``Trainer.run``;
2. SB3 PPO on the same batched world, ``hppo_uav.make_sb3_vec_env(32)`` (observations normalised by
   SB3's ``VecNormalize``, as ours are by the learner);
3. SB3 PPO on a ``DummyVecEnv`` of 32 single ``gymnasium.make`` envs (the usual SB3 set-up), as a
   second comparison.

The machine may be shared, so the contenders alternate: each round runs every contender for
``--iterations`` iterations (its first iteration a warm-up). Just before each of our updates a
1024 x 256 x 256 fp32 matmul is timed on the run's torch threads (and left out of the iteration's
time). Reported: medians over all measured
iterations, the ratios to SB3 on the batched world (median over rounds of the per-round ratio),
each phase's share of an iteration (collection, update, other: logging, learning-rate schedule,
checkpoints), and flat PPO's update as matmul work done (forward and backward of the networks'
linear layers) per second, as a share of the matmul rate measured just before it. Each throughput
is given twice: per second of wall time, and per second of the process's CPU time (time.process_time,
the probe's left out), which a machine shared with other jobs disturbs far less; with --threads 1
every contender runs on one thread, so its CPU time is its work. Last, the networks' forward and
backward passes alone, timed the same way: how much of the update's gap to the matmul rate lies in
the passes themselves.

Last, the decision latency of one UAV (batch 1) with the trained-policy controller (numpy forward
pass), median of 20,000 calls, flat and hierarchical, and a bare numpy 3 x 256 forward pass.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import statistics
import tempfile
import time

import gymnasium as gym
import numpy as np
import torch

import hppo_uav
from hppo_uav.learners.policy import TrainedPolicy
from hppo_uav.learners.ppo import PPO, MLPPass
from hppo_uav.learners.train import TrainConfig, Trainer
from hppo_uav.threads import limit_threads


class PhaseTimedTrainer(Trainer):
    """The trainer with the wall time of each collection and each update recorded, and the matmul
    rate measured just before each update (so a shared machine's load is the same for both)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.collect_s: list[float] = []
        self.update_s: list[float] = []
        self.probe_s: list[float] = []
        self.probe_cpu_s: list[float] = []
        self.matmul_gflops: list[tuple[float, float]] = []
        self.update_cpu_s: list[float] = []

    def _timed(self, store: list[float], fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        store.append(time.perf_counter() - t0)
        return out

    def _collect_flat(self) -> dict:
        return self._timed(self.collect_s, super()._collect_flat)

    def _collect_hier(self, s):
        return self._timed(self.collect_s, super()._collect_hier, s)

    def _update(self, stats: dict, carried):
        t0, cpu0 = time.perf_counter(), time.process_time()
        self.matmul_gflops.append(matmul_gflops(repeats=20))
        self.probe_s.append(time.perf_counter() - t0)
        self.probe_cpu_s.append(time.process_time() - cpu0)
        cpu0 = time.process_time()
        out = self._timed(self.update_s, super()._update, stats, carried)
        self.update_cpu_s.append(time.process_time() - cpu0)
        return out


def mlp_flops_per_sample(n_in: int, hidden: tuple[int, ...], n_out: int) -> float:
    """Matmul FLOPs of one sample through an MLP, forward and backward (weight and input
    gradients; the first layer needs no input gradient)."""
    widths = [n_in, *hidden, n_out]
    macs = [a * b for a, b in itertools.pairwise(widths)]
    return 2.0 * (sum(macs) + sum(macs) + sum(macs[1:]))


def update_flops(trainer: Trainer) -> float:
    """Matmul FLOPs of one flat-PPO update (every epoch runs, target_kl is off by default)."""
    low, cfg = trainer.low, trainer.cfg.low
    per_sample = sum(mlp_flops_per_sample(net[0].in_features, cfg.hidden, net[-1].out_features)
                     for net in (low.model.actor, low.model.critic))
    return per_sample * trainer.cfg.batch_steps * cfg.update_epochs


def bench_config(algo: str, scenario: str, shape: tuple[int, int] | None) -> TrainConfig:
    """The default TrainConfig, or the default with num_envs x num_steps = shape."""
    cfg = TrainConfig(algo=algo, scenario=scenario, seed=0)
    if shape is not None:
        cfg.num_envs, cfg.num_steps = shape
    return cfg


class Ours:
    def __init__(self, algo: str, scenario: str, shape: tuple[int, int] | None = None) -> None:
        self.algo, self.scenario, self.shape = algo, scenario, shape
        self.sps: list[float] = []
        self.cpu_sps: list[float] = []
        """Env steps per second of this process's CPU time: what a machine shared with other jobs still measures."""
        self.shares: list[tuple[float, float, float]] = []
        self.update_s: list[float] = []
        self.update_share_of_matmul: list[float] = []
        self.update_cpu_share_of_matmul: list[float] = []
        """The same per second of CPU time: what a machine shared with other jobs still measures."""
        self.matmul_gflops: list[float] = []
        self.flops = 0.0
        self.run_dir = ""

    def run(self, iterations: int) -> None:
        cfg = bench_config(self.algo, self.scenario, self.shape)
        cfg.total_steps = cfg.batch_steps * iterations
        cfg.checkpoint_every = iterations  # one checkpoint, after the timed iterations
        self.run_dir = tempfile.mkdtemp(prefix=f"bench-{self.algo}-")
        trainer = PhaseTimedTrainer(cfg, self.run_dir)
        self.flops = update_flops(trainer)
        self.dims = (trainer.low.model.obs_dim, trainer.low.model.act_dim)
        marks: list[float] = []
        cpu_marks: list[float] = []
        trainer.run(lambda step, row: (marks.append(time.perf_counter()), cpu_marks.append(time.process_time())))
        for j in range(1, iterations):
            # From one iteration's end to the next: the whole loop, logging and checkpoints included.
            total = marks[j] - marks[j - 1] - trainer.probe_s[j]
            c, u = trainer.collect_s[j], trainer.update_s[j]
            self.sps.append(cfg.batch_steps / total)
            self.cpu_sps.append(cfg.batch_steps / (cpu_marks[j] - cpu_marks[j - 1] - trainer.probe_cpu_s[j]))
            self.update_s.append(u)
            wall_rate, cpu_rate = trainer.matmul_gflops[j]
            self.matmul_gflops.append(wall_rate)
            self.update_share_of_matmul.append(self.flops / u / 1e9 / wall_rate)
            self.update_cpu_share_of_matmul.append(self.flops / trainer.update_cpu_s[j] / 1e9 / cpu_rate)
            self.shares.append((c / total, u / total, max(0.0, 1.0 - (c + u) / total)))


class SB3:
    def __init__(self, batched: bool, scenario: str, shape: tuple[int, int] | None = None) -> None:
        self.batched, self.scenario, self.shape = batched, scenario, shape
        self.sps: list[float] = []
        self.cpu_sps: list[float] = []
        self.shares: list[tuple[float, float, float]] = []

    def run(self, iterations: int) -> None:
        from stable_baselines3 import PPO
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        cfg = bench_config("ppo", self.scenario, self.shape)
        low = cfg.low
        if self.batched:
            venv = hppo_uav.make_sb3_vec_env(cfg.num_envs, self.scenario)
        else:
            venv = DummyVecEnv([lambda: gym.make(hppo_uav.ENV_ID, scenario=self.scenario)] * cfg.num_envs)
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0, gamma=low.gamma)
        model = PPO("MlpPolicy", venv, n_steps=cfg.num_steps, batch_size=cfg.batch_steps // low.num_minibatches,
                    n_epochs=low.update_epochs, learning_rate=low.learning_rate, gamma=low.gamma,
                    gae_lambda=low.gae_lambda, clip_range=low.clip_coef,
                    clip_range_vf=low.clip_coef if low.clip_vloss else None,
                    ent_coef=low.ent_coef, vf_coef=low.vf_coef, max_grad_norm=low.max_grad_norm, seed=0,
                    device="cpu", policy_kwargs={"net_arch": {"pi": list(low.hidden), "vf": list(low.hidden)},
                                                 "activation_fn": torch.nn.ReLU,
                                                 "log_std_init": low.init_log_std}, verbose=0)

        class Marks(BaseCallback):
            def __init__(self) -> None:
                super().__init__()
                self.starts: list[float] = []
                self.cpu_starts: list[float] = []
                self.ends: list[float] = []

            def _on_rollout_start(self) -> None:
                self.starts.append(time.perf_counter())
                self.cpu_starts.append(time.process_time())

            def _on_rollout_end(self) -> None:
                self.ends.append(time.perf_counter())

            def _on_step(self) -> bool:
                return True

        marks = Marks()
        model.learn(total_timesteps=cfg.batch_steps * iterations, callback=marks)
        marks.starts.append(time.perf_counter())
        marks.cpu_starts.append(time.process_time())
        for j in range(1, iterations):
            total = marks.starts[j + 1] - marks.starts[j]
            collect = marks.ends[j] - marks.starts[j]
            self.sps.append(cfg.batch_steps / total)
            self.cpu_sps.append(cfg.batch_steps / (marks.cpu_starts[j + 1] - marks.cpu_starts[j]))
            self.shares.append((collect / total, 1.0 - collect / total, 0.0))
        venv.close()


def matmul_gflops(repeats: int = 50) -> tuple[float, float]:
    """The fp32 rate of a 1024 x 256 x 256 matmul on the current torch threads: per second of wall
    time (median of the repeats) and per second of this process's CPU time (over all repeats)."""
    a, b = torch.randn(1024, 256), torch.randn(256, 256)
    a @ b
    times = []
    cpu0 = time.process_time()
    for _ in range(repeats):
        t0 = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - t0)
    cpu = time.process_time() - cpu0
    flops = 2 * 1024 * 256 * 256
    return flops / statistics.median(times) / 1e9, flops * repeats / cpu / 1e9


def passes_share_of_matmul(obs_dim: int, act_dim: int, cfg: TrainConfig, rounds: int = 5) -> float:
    """The networks' forward and backward passes alone (``MLPPass``, the update's, on minibatches of
    the update's size: no loss, no optimiser, no gathering) as matmul work per CPU second, a share of
    the matmul rate measured just before each round (median over rounds): the part of the gap to the
    matmul rate that lies in the passes themselves (their ReLU, bias and in-place work, and the
    products on the update's own buffers)."""
    low = cfg.low
    learner = PPO(obs_dim, act_dim, low, cfg.num_envs, cfg.num_steps)
    mb = max(1, math.ceil(cfg.batch_steps / low.num_minibatches))
    x = torch.randn(mb, obs_dim)
    per_sample = sum(mlp_flops_per_sample(net[0].in_features, low.hidden, net[-1].out_features)
                     for net in (learner.model.actor, learner.model.critic))
    passes = [(MLPPass(learner.model.actor, low.activation), torch.ones(mb, learner.model.actor[-1].out_features)),
              (MLPPass(learner.model.critic, low.activation), torch.ones(mb, 1))]
    shares = []
    with torch.no_grad():
        for _ in range(rounds):
            _, cpu_rate = matmul_gflops(repeats=20)
            cpu0 = time.process_time()
            for _ in range(low.update_epochs * low.num_minibatches):
                for mlp_pass, grad in passes:
                    mlp_pass.forward(x)
                    mlp_pass.backward(grad)
            cpu = time.process_time() - cpu0
            shares.append(per_sample * mb * low.update_epochs * low.num_minibatches / cpu / 1e9 / cpu_rate)
    return statistics.median(shares)


def latency(run_dir: str, scenario: str, calls: int = 20_000) -> float:
    policy = TrainedPolicy.load(run_dir)
    env = gym.make(hppo_uav.ENV_ID, scenario=scenario)
    obs, _ = env.reset(seed=0)
    policy.reset()
    times = np.empty(calls)
    x = obs[None, :].astype(np.float64)
    for j in range(calls):
        t0 = time.perf_counter()
        policy(x)
        times[j] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def numpy_forward_us(calls: int = 20_000) -> float:
    rng = np.random.default_rng(0)
    shapes = [(18, 256), (256, 256), (256, 256), (256, 2)]
    ws = [rng.normal(size=s).astype(np.float32) for s in shapes]
    x = rng.normal(size=(1, 18)).astype(np.float32)
    times = np.empty(calls)
    for j in range(calls):
        t0 = time.perf_counter()
        h = x
        for w in ws[:-1]:
            h = np.maximum(h @ w, 0.0)
        h @ ws[-1]
        times[j] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def _median_shares(shares: list[tuple[float, float, float]]) -> list[float]:
    return [statistics.median(s[k] for s in shares) for k in range(3)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=5, help="rounds of alternation (default 5)")
    p.add_argument("--iterations", type=int, default=3,
                   help="iterations per contender per round, the first a warm-up (default 3)")
    p.add_argument("--scenario", default="paper-15")
    p.add_argument("--threads", type=int, default=0,
                   help="torch and numba threads for every contender (default 0: torch's default)")
    p.add_argument("--envs", type=int, default=0, help="num_envs for every contender (default 0: TrainConfig's)")
    p.add_argument("--steps", type=int, default=0, help="num_steps for every contender (default 0: TrainConfig's)")
    p.add_argument("--json", help="also write the figures to this JSON file")
    args = p.parse_args()
    if (args.envs > 0) != (args.steps > 0):
        p.error("give --envs and --steps together")
    shape = (args.envs, args.steps) if args.envs > 0 else None
    if args.threads > 0:
        limit_threads(args.threads)
    if args.iterations < 2:
        p.error("--iterations must be >= 2 (the first of each round is a warm-up)")
    contenders = {
        "ours_ppo": Ours("ppo", args.scenario, shape),
        "ours_hppo": Ours("hppo", args.scenario, shape),
        "sb3_batched": SB3(True, args.scenario, shape),
        "sb3_dummyvec": SB3(False, args.scenario, shape),
    }
    per_round: dict[str, list[float]] = {name: [] for name in contenders}
    cpu_per_round: dict[str, list[float]] = {name: [] for name in contenders}
    for _ in range(args.rounds):
        for name, contender in contenders.items():
            before = len(contender.sps)
            contender.run(args.iterations)
            per_round[name].append(statistics.median(contender.sps[before:]))
            cpu_per_round[name].append(statistics.median(contender.cpu_sps[before:]))
    sps = {name: statistics.median(c.sps) for name, c in contenders.items()}
    cpu_sps = {name: statistics.median(c.cpu_sps) for name, c in contenders.items()}

    def ratios(rounds: dict[str, list[float]]) -> dict[str, float]:
        return {name: statistics.median(a / b for a, b in zip(rounds[name], rounds["sb3_batched"], strict=True))
                for name in contenders}

    ratio, cpu_ratio = ratios(per_round), ratios(cpu_per_round)
    shares = {name: _median_shares(c.shares) for name, c in contenders.items()}
    ppo = contenders["ours_ppo"]
    assert isinstance(ppo, Ours)
    matmul_rate = statistics.median(ppo.matmul_gflops)
    update_rate = ppo.flops / statistics.median(ppo.update_s) / 1e9
    update_share = statistics.median(ppo.update_share_of_matmul)
    update_cpu_share = statistics.median(ppo.update_cpu_share_of_matmul)
    hppo_dir = contenders["ours_hppo"].run_dir  # type: ignore[attr-defined]
    passes_share = passes_share_of_matmul(*ppo.dims, bench_config("ppo", args.scenario, shape))
    res = {
        "scenario": args.scenario,
        "num_envs_x_num_steps": list(shape or (TrainConfig().num_envs, TrainConfig().num_steps)),
        "torch_threads": torch.get_num_threads(),
        "rounds": args.rounds,
        "measured_iterations": len(ppo.sps),
        "sps": sps,
        "sps_per_round": per_round,
        "ratio_vs_sb3_batched": ratio,
        "sps_per_cpu_second": cpu_sps,
        "sps_per_cpu_second_per_round": cpu_per_round,
        "ratio_vs_sb3_batched_cpu_time": cpu_ratio,
        "phase_shares_collect_update_other": shares,
        "matmul_gflops": matmul_rate,
        "matmul_gflops_per_iteration": ppo.matmul_gflops,
        "ppo_update_gflops": update_rate,
        "ppo_update_share_of_matmul": update_share,
        "ppo_update_share_of_matmul_per_iteration": ppo.update_share_of_matmul,
        "ppo_update_share_of_matmul_cpu_time": update_cpu_share,
        "ppo_update_share_of_matmul_cpu_time_per_iteration": ppo.update_cpu_share_of_matmul,
        "ppo_passes_alone_share_of_matmul_cpu_time": passes_share,
        "hppo_cost_over_ppo": sps["ours_ppo"] / sps["ours_hppo"] - 1.0,
        "decision_us_ppo": latency(ppo.run_dir, args.scenario),
        "decision_us_hppo": latency(hppo_dir, args.scenario),
        "numpy_3x256_forward_us": numpy_forward_us(),
    }
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    labels = {
        "ours_ppo": "ours, flat PPO 3x256",
        "ours_hppo": "ours, H-PPO 3x256 + 3x64",
        "sb3_batched": f"SB3 PPO, make_sb3_vec_env({res['num_envs_x_num_steps'][0]})",
        "sb3_dummyvec": f"SB3 PPO, DummyVecEnv of {res['num_envs_x_num_steps'][0]}",
    }
    envs, steps = res["num_envs_x_num_steps"]
    print(f"training on {args.scenario}, {envs} envs x {steps} steps, {args.rounds} alternating rounds, "
          f"{len(ppo.sps)} measured iterations each, {res['torch_threads']} torch threads")
    print("| | env-steps/s (median) | vs SB3 on make_sb3_vec_env | env-steps per CPU s | vs SB3, CPU time "
          "| collection | update | other |")
    print("|---|---|---|---|---|---|---|---|")
    for name, label in labels.items():
        c, u, o = shares[name]
        print(f"| {label} | {sps[name]:,.0f} | {ratio[name]:.2f}x | {cpu_sps[name]:,.0f} | {cpu_ratio[name]:.2f}x "
              f"| {c:.0%} | {u:.0%} | {o:.0%} |")
    print(f"H-PPO's extra cost over flat PPO: {res['hppo_cost_over_ppo']:+.0%}")
    print(f"fp32 matmul 1024x256x256, just before each flat-PPO update: {matmul_rate:.0f} GFLOP/s (median)")
    print(f"flat PPO update: {update_rate:.0f} GFLOP/s of matmul work (median); median per iteration "
          f"{update_share:.0%} of the matmul rate measured just before it; per second of CPU time "
          f"(this process's share of a loaded machine): {update_cpu_share:.0%}")
    print(f"the networks' passes alone (no loss, no optimiser), per CPU second: {passes_share:.0%} of the matmul rate")
    print("decision latency, one UAV (median us per call):")
    print(f"  flat PPO policy   {res['decision_us_ppo']:6.1f}")
    print(f"  H-PPO policy      {res['decision_us_hppo']:6.1f}")
    print(f"  bare numpy 3x256  {res['numpy_3x256_forward_us']:6.1f}")


if __name__ == "__main__":
    main()
