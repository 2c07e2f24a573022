"""The Stable-Baselines3 adapter: SB3's own checks, and its algorithms running on it unchanged."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3 import DDPG, PPO, SAC
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import VecMonitor

import hppo_uav
from hppo_uav.world.scenario import FixedMap


def test_sb3_check_env_on_single_env():
    sb3_check_env(hppo_uav.ManeuverEnv("paper-5"), warn=True)


@pytest.mark.parametrize("algo", [PPO, SAC, DDPG])
def test_sb3_algorithms_train_a_few_hundred_steps(algo):
    venv = VecMonitor(hppo_uav.make_sb3_vec_env(4, "paper-5", seed=0))
    kwargs = {"n_steps": 64, "batch_size": 64} if algo is PPO else {"learning_starts": 64, "buffer_size": 2000}
    model = algo("MlpPolicy", venv, seed=0, verbose=0, **kwargs)
    model.learn(total_timesteps=300)
    assert model.num_timesteps >= 300
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (4, 2) and np.all(np.abs(action) <= 1.0)


def test_terminal_observation_and_timelimit_flags():
    # A fixed map where flying straight times out after 3 steps: truncation must reach SB3 as such.
    m = FixedMap(start_xy_m=(100.0, 100.0), target_xy_m=(900.0, 500.0), heading_deg=0.0)
    venv = hppo_uav.make_sb3_vec_env(2, m, seed=0, max_steps=3)
    obs = venv.reset()
    for _ in range(3):
        venv.step_async(np.zeros((2, 2)))
        new_obs, _, done, infos = venv.step_wait()
    assert done.all()
    for i in range(2):
        assert infos[i]["TimeLimit.truncated"] is True
        assert infos[i]["event"] == "timeout" and infos[i]["is_success"] is False
        assert infos[i]["terminal_observation"].shape == obs.shape[1:]
        assert infos[i]["terminal_observation"][4] == pytest.approx(1.0)  # t / T at the end
    np.testing.assert_allclose(new_obs, obs)  # reset to the same fixed map
