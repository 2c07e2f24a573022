"""Stable-Baselines3 adapter: the batched environment as an SB3 ``VecEnv``.

SB3 resets a finished sub-env inside the same step and hands the last observation over in
``infos[i]["terminal_observation"]``; a time-limit end is flagged ``"TimeLimit.truncated"`` so SB3
bootstraps from it. Both come from the vector env's SAME_STEP autoreset, so there is still one
physics core. Importing this module imports SB3 (and torch).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv

from hppo_uav.envs.vector import ManeuverVectorEnv
from hppo_uav.world.physics import EVENT_NAMES, TERM_NAMES


class SB3VecEnv(VecEnv):
    """Wraps a ``ManeuverVectorEnv`` in SAME_STEP autoreset mode for any SB3 algorithm."""

    def __init__(self, venv: ManeuverVectorEnv, reward_scale: float = 1.0) -> None:
        if venv.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError("SB3VecEnv needs a ManeuverVectorEnv with autoreset_mode=SAME_STEP")
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self.reward_scale = float(reward_scale)
        """Rewards handed to SB3 are multiplied by this; ``info["episode"]`` keeps the world's return."""
        self._actions: np.ndarray | None = None
        self._seed_next: int | list[int] | None = None
        self._ep_return = np.zeros(venv.num_envs)
        self._ep_length = np.zeros(venv.num_envs, np.int64)

    def reset(self) -> np.ndarray:
        seed, self._seed_next = self._seed_next, None
        obs, _ = self.venv.reset(seed=seed)
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0
        return obs

    def seed(self, seed: int | list[int] | None = None) -> Sequence[int | None]:
        """The next ``reset()`` seeds sub-env i with seed + i (or with seed[i], given a list)."""
        self._seed_next = seed
        if isinstance(seed, list):
            return list(seed)
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs, 2)

    def step_wait(self):
        assert self._actions is not None, "step_async first"
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        done = terminated | truncated
        self._ep_return += reward
        self._ep_length += 1
        # Every sub-env's info carries this step's event, reward terms and cost, as the Gymnasium
        # envs do; a finished one also what SB3 needs to bootstrap and log.
        events = info["event"].tolist()
        costs = info["cost"].tolist()
        terms = [info["reward_terms"][name].tolist() for name in TERM_NAMES]
        infos: list[dict[str, Any]] = [
            {"event": EVENT_NAMES[events[i]], "cost": costs[i],
             "reward_terms": {name: column[i] for name, column in zip(TERM_NAMES, terms, strict=True)}}
            for i in range(self.num_envs)
        ]
        for i in np.flatnonzero(done):
            d = infos[i]
            d["terminal_observation"] = info["final_obs"][i]
            d["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            d["is_success"] = bool(info["is_success"][i])
            # What SB3's Monitor adds: the episode's (unscaled) return and length, for ep_info_buffer.
            d["episode"] = {"r": float(self._ep_return[i]), "l": int(self._ep_length[i])}
        self._ep_return[done] = 0.0
        self._ep_length[done] = 0
        if self.reward_scale != 1.0:
            reward = reward * np.float32(self.reward_scale)
        return obs, reward, done, infos

    def close(self) -> None:
        self.venv.close()

    # The sub-envs share one batched env, so attributes and methods are the batch's: get_attr gives
    # its value once per index, and env_method calls the method once (it acts on the whole batch).

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
        result = getattr(self.venv, method_name)(*args, **kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _indices(self, indices: Any) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices
