"""Training throughput and decision latency, side by side in one run.

    python benchmarks/bench_train.py [--iterations 6] [--scenario paper-15] [--json]

1. Our flat PPO and H-PPO (default TrainConfig: the paper's 3 x 256 low level, 3 x 64 high level)
   on the batched world: env-steps/s per iteration, median after one warm-up iteration.
2. Stable-Baselines3 PPO with the same hyperparameters (rollout 256 steps per env, minibatch of the
   same size, same epochs, 3 x 256 ReLU actor and critic, same learning rate, clip and GAE) on 8
   single environments in a DummyVecEnv: env-steps/s per rollout-and-update cycle, median.
3. Decision latency of one UAV (batch 1) with the trained-policy controller (numpy forward pass):
   median of 20,000 calls, flat and hierarchical, and a bare numpy 3 x 256 forward pass for scale.

Quote ratios and medians: the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time

import gymnasium as gym
import numpy as np
import torch

import hppo_uav
from hppo_uav.learners.policy import TrainedPolicy
from hppo_uav.learners.train import TrainConfig, Trainer


def ours(algo: str, scenario: str, iterations: int) -> tuple[float, TrainConfig, str]:
    cfg = TrainConfig(algo=algo, scenario=scenario, seed=0)
    cfg.total_steps = cfg.batch_steps * iterations
    out = tempfile.mkdtemp(prefix=f"bench-{algo}-")
    sps: list[float] = []
    Trainer(cfg, out).run(lambda step, row: sps.append(row["charts/SPS"]))
    return statistics.median(sps[1:]), cfg, out


def sb3(cfg: TrainConfig, scenario: str, cycles: int) -> float:
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    n_envs = 8
    venv = DummyVecEnv([lambda: gym.make(hppo_uav.ENV_ID, scenario=scenario) for _ in range(n_envs)])
    low = cfg.low
    batch = cfg.batch_steps // low.num_minibatches  # the same minibatch size as ours
    model = PPO("MlpPolicy", venv, n_steps=cfg.num_steps, batch_size=batch, n_epochs=low.update_epochs,
                learning_rate=low.learning_rate, gamma=low.gamma, gae_lambda=low.gae_lambda, clip_range=low.clip_coef,
                ent_coef=low.ent_coef, vf_coef=low.vf_coef, max_grad_norm=low.max_grad_norm, seed=0, device="cpu",
                policy_kwargs={"net_arch": {"pi": list(low.hidden), "vf": list(low.hidden)},
                               "activation_fn": torch.nn.ReLU}, verbose=0)

    class Timer(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.marks: list[float] = []

        def _on_rollout_start(self) -> None:
            self.marks.append(time.perf_counter())

        def _on_step(self) -> bool:
            return True

    timer = Timer()
    steps = n_envs * cfg.num_steps
    model.learn(total_timesteps=steps * (cycles + 1), callback=timer)
    timer.marks.append(time.perf_counter())
    cycle_s = np.diff(timer.marks)[1:]
    return statistics.median(steps / cycle_s)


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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=6, help="training iterations per learner (default 6)")
    p.add_argument("--scenario", default="paper-15")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    ppo_sps, cfg, ppo_dir = ours("ppo", args.scenario, args.iterations)
    hppo_sps, _, hppo_dir = ours("hppo", args.scenario, args.iterations)
    sb3_sps = sb3(cfg, args.scenario, max(2, args.iterations // 2))
    res = {
        "scenario": args.scenario,
        "torch_threads": torch.get_num_threads(),
        "ours_ppo_sps": ppo_sps,
        "ours_hppo_sps": hppo_sps,
        "sb3_ppo_dummyvec8_sps": sb3_sps,
        "ratio_ppo_vs_sb3": ppo_sps / sb3_sps,
        "ratio_hppo_vs_sb3": hppo_sps / sb3_sps,
        "decision_us_ppo": latency(ppo_dir, args.scenario),
        "decision_us_hppo": latency(hppo_dir, args.scenario),
        "numpy_3x256_forward_us": numpy_forward_us(),
    }
    if args.json:
        print(json.dumps(res, indent=2))
        return
    print(f"training throughput on {args.scenario} (env-steps/s, median of {args.iterations - 1} iterations):")
    print(f"  ours, flat PPO 3x256          {ppo_sps:10,.0f}   {res['ratio_ppo_vs_sb3']:.1f}x SB3")
    print(f"  ours, H-PPO 3x256 + 3x64      {hppo_sps:10,.0f}   {res['ratio_hppo_vs_sb3']:.1f}x SB3")
    print(f"  SB3 PPO, DummyVecEnv of 8     {sb3_sps:10,.0f}")
    print("decision latency, one UAV (median us per call):")
    print(f"  flat PPO policy   {res['decision_us_ppo']:6.1f}")
    print(f"  H-PPO policy      {res['decision_us_hppo']:6.1f}")
    print(f"  bare numpy 3x256  {res['numpy_3x256_forward_us']:6.1f}")


if __name__ == "__main__":
    main()
