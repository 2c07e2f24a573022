"""The PPO core against a published anchor: Gymnasium's Pendulum-v1.

RL Baselines3 Zoo reports SB3 PPO at -172 +- 104 after 100k steps with its tuned hyperparameters
(gamma 0.9, gae_lambda 0.95, 10 epochs, n_steps 1024, 4 envs, lr 1e-3, batch 64, normalised
observations and rewards). The target here: a mean return of at least -200 within 200k steps on each
of 3 seeds, using the same core as flat PPO and H-PPO (``hppo_uav.learners``) with those settings.

    python benchmarks/ppo_pendulum.py [--seeds 0 1 2] [--steps 200000] [--out runs/pendulum]

It prints, per seed, the mean return of 20 test episodes with the deterministic (mean) action.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import gymnasium as gym
import numpy as np
import torch

from hppo_uav.learners.ppo import PPOConfig
from hppo_uav.learners.train import TrainConfig, Trainer


def zoo_config(seed: int, steps: int) -> TrainConfig:
    ppo = PPOConfig(hidden=(64, 64), activation="tanh", learning_rate=1e-3, anneal_lr=True, gamma=0.9,
                    gae_lambda=0.95, clip_coef=0.2, clip_vloss=False, update_epochs=10, num_minibatches=64,
                    ent_coef=0.0, max_grad_norm=0.5, vf_coef=0.5, init_log_std=0.0)
    return TrainConfig(algo="ppo", env_id="Pendulum-v1", total_steps=steps, seed=seed, num_envs=4, num_steps=1024,
                       reward_scale=1.0, norm_reward=True, low=ppo, checkpoint_every=10**9, torch_threads=1)


def test_return(trainer: Trainer, episodes: int = 20, seed: int = 10_000) -> float:
    env = gym.make("Pendulum-v1")
    model = trainer.low.model
    total = []
    for j in range(episodes):
        obs, _ = env.reset(seed=seed + j)
        ret, done = 0.0, False
        while not done:
            with torch.no_grad():
                x = model.normalize(torch.as_tensor(obs[None], dtype=torch.float32))
                mean, _ = model.mean_and_log_std(x)
            obs, r, term, trunc, _ = env.step(np.clip(mean.numpy()[0], -2, 2))
            ret += float(r)
            done = term or trunc
        total.append(ret)
    return float(np.mean(total))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--steps", type=int, default=200_000)
    p.add_argument("--out", default=None, help="run folders (default: a temporary folder)")
    args = p.parse_args()
    results = {}
    for seed in args.seeds:
        out = args.out or tempfile.mkdtemp(prefix="pendulum-")
        t0 = time.perf_counter()
        trainer = Trainer(zoo_config(seed, args.steps), f"{out}/seed{seed}")
        row = trainer.run()
        ret = test_return(trainer)
        results[seed] = ret
        print(f"seed {seed}: test return {ret:8.1f}  (last training episodes {row['charts/episodic_return']:8.1f}, "
              f"{time.perf_counter() - t0:5.0f} s)", flush=True)
    rets = np.array(list(results.values()))
    ok = bool((rets >= -200).all())
    print(json.dumps({"steps": args.steps, "test_return": results, "mean": float(rets.mean()), "all_ge_-200": ok}))


if __name__ == "__main__":
    main()
