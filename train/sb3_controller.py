"""A trained Stable-Baselines3 policy behind the Controller interface."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from controllers.base import TimedController

POLICY_DIR = Path(__file__).resolve().parent / "policies"


class PolicyFileError(ValueError):
    """A model file is missing or unreadable; the message names it."""


def shipped_policy_path(name: str = "ppo") -> Path:
    return POLICY_DIR / f"{name}.zip"


class SB3Controller(TimedController):
    """``SB3Controller(env, model_path, obs_norm_path=None, trained_action_mode="residual")``.

    Acts deterministically (the policy's mean). Observations are normalised with the
    training run's VecNormalize statistics (``obs_norm.npz``: mean, var, clip_obs, epsilon)
    when given. The policy's action is converted from the mode it was trained in to the
    env's (residual = correction added to ``info["driver_action"]``).
    """

    def __init__(self, env, model_path, obs_norm_path=None, trained_action_mode="residual"):
        super().__init__(env)
        from stable_baselines3 import PPO, SAC
        p = Path(model_path)
        if not p.is_file():
            raise PolicyFileError(f"model file {p} does not exist")
        if not zipfile.is_zipfile(p):
            raise PolicyFileError(f"model file {p} is not a Stable-Baselines3 zip archive")
        self.model = None
        errors = []
        for cls in (PPO, SAC):
            try:
                self.model = cls.load(p, device="cpu")
                break
            except Exception as e:  # noqa: BLE001 - try the next algorithm, then report
                errors.append(f"{cls.__name__}: {type(e).__name__}: {e}")
        if self.model is None:
            raise PolicyFileError(f"model file {p} cannot be loaded ({'; '.join(errors)})")
        space = env.observation_space
        if self.model.observation_space.shape != space.shape:
            raise PolicyFileError(f"model file {p} expects observations of shape "
                                  f"{self.model.observation_space.shape}, the env gives "
                                  f"{space.shape} (obs_mode mismatch?)")
        self.norm = None
        if obs_norm_path is not None:
            q = Path(obs_norm_path)
            if not q.is_file():
                raise PolicyFileError(f"observation statistics {q} do not exist")
            try:
                d = np.load(q)
                self.norm = (d["mean"], d["var"], float(d["clip_obs"]), float(d["epsilon"]))
            except Exception as e:  # noqa: BLE001
                raise PolicyFileError(f"observation statistics {q} are unreadable: {e}") from None
        if trained_action_mode not in ("absolute", "residual"):
            raise ValueError(f"trained_action_mode {trained_action_mode!r}: 'absolute' or "
                             "'residual'")
        self.trained_action_mode = trained_action_mode

    @classmethod
    def from_pretrained(cls, env, name: str = "ppo") -> "SB3Controller":
        """The policy shipped in the package (``train/policies/<name>.zip``)."""
        p = shipped_policy_path(name)
        norm = p.with_name(f"{name}_obs_norm.npz")
        return cls(env, p, norm if norm.is_file() else None, "residual")

    def _act(self, obs, info):
        o = np.asarray(obs, dtype=np.float32)
        if self.norm is not None:
            mean, var, clip, eps = self.norm
            o = np.clip((o - mean) / np.sqrt(var + eps), -clip, clip).astype(np.float32)
        a, _ = self.model.predict(o, deterministic=True)
        a = np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0)
        driver = np.asarray(info["driver_action"], dtype=np.float64)
        env_mode = getattr(self.env.unwrapped, "action_mode", "absolute")
        if self.trained_action_mode == env_mode:
            return a
        if self.trained_action_mode == "residual":       # env absolute
            return np.clip(driver + a, -1.0, 1.0)
        return a - driver                                   # trained absolute, env residual
