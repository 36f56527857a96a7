"""Stable-Baselines3's ``VecEnv`` on :class:`rollover_gym.envs.batched.BatchedVectorEnv`:
several envs per worker process, one message per worker and step (issue 15.4).

A drop-in for ``SubprocVecEnv`` (``make_vec_env(..., vec_env_cls=BatchedSubprocVecEnv,
vec_env_kwargs={"num_workers": 2})``) with SB3's semantics: an env that ends is reset in
the same step, its last observation in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` set when it was cut by the time limit (the workers run
Gymnasium's ``SyncVectorEnv`` with ``AutoresetMode.SAME_STEP``; ``final_obs`` and
``final_info`` become SB3's entries here).
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from rollover_gym.envs.batched import BatchedVectorEnv


def _get_attr(env: gym.Env, name: str) -> Any:
    return env.get_wrapper_attr(name)


def _set_attr(env: gym.Env, name: str, value: Any) -> None:
    env.set_wrapper_attr(name, value)


def _env_method(env: gym.Env, name: str, args: tuple, kwargs: dict) -> Any:
    return env.get_wrapper_attr(name)(*args, **kwargs)


def _is_wrapped(env: gym.Env, wrapper_class: type) -> bool:
    from stable_baselines3.common.env_util import is_wrapped
    return is_wrapped(env, wrapper_class)


def _unbatch(info: dict, i: int) -> dict:
    """Env ``i``'s entries of a Gymnasium vector ``info`` (arrays with ``_key`` masks)."""
    out = {}
    for key, val in info.items():
        if key[:1] == "_" or not info.get("_" + key, np.zeros(i + 1, bool))[i]:
            continue
        out[key] = _unbatch(val, i) if isinstance(val, dict) else val[i]
    return out


class BatchedSubprocVecEnv(VecEnv):
    """SB3 ``VecEnv``: ``len(env_fns)`` envs in ``num_workers`` processes (default one per
    core). ``info_keys``: the ``info`` entries the workers send (``None``: all; SB3's
    ``Monitor`` needs none of them, its ``episode`` entry is always kept)."""

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], num_workers: int | None = None,
                 info_keys: Sequence[str] | None = None, start_method: str = "spawn") -> None:
        keys = None if info_keys is None else tuple(info_keys) + ("episode",)
        self.venv = BatchedVectorEnv(env_fns, num_workers, info_keys=keys, context=start_method,
                                     autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
        super().__init__(len(env_fns), self.venv.single_observation_space,
                         self.venv.single_action_space)
        self._actions = None

    def reset(self):
        seeds = [None if s is None else int(s) for s in self._seeds]
        opts = [o for o in self._options if o]
        obs, _ = self.venv.reset(seed=seeds, options=opts[0] if opts else None)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, rew, term, trunc, info = self.venv.step(self._actions)
        dones = term | trunc
        infos = []
        for i in range(self.num_envs):
            if dones[i] and "final_info" in info:
                env_info = _unbatch(info["final_info"], i)
                env_info["terminal_observation"] = info["final_obs"][i]
                env_info["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            else:
                env_info = _unbatch(info, i)
            infos.append(env_info)
        return obs, rew.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def _pick(self, values: list, indices) -> list:
        return [values[i] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices=None) -> list:
        return self._pick(self.venv.apply(_get_attr, attr_name), indices)

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        if indices is not None and list(self._get_indices(indices)) != list(range(self.num_envs)):
            raise NotImplementedError("set_attr on a subset of the envs")
        self.venv.apply(_set_attr, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        return self._pick(self.venv.apply(_env_method, method_name, method_args,
                                          method_kwargs), indices)

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return self._pick(self.venv.apply(_is_wrapped, wrapper_class), indices)

    def get_images(self) -> Sequence[np.ndarray | None]:
        return list(self.venv.call("render"))
