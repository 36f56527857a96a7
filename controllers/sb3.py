"""A trained Stable-Baselines3 policy behind the Controller interface."""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np

from rollover_gym.envs.actions import ActionMap

from .base import TimedController
from .boom_guard import BOOM_GUARD_M, check_guard_m, guarded_boom_action

# the speed shield's margin below the cost's LTR limit (target 0.8 - 0.2 = 0.6), on by
# default: on the tuning seeds (accident + generated:accident:20:7 + :30:3, 59 episodes,
# 2026-12-23) the shipped policy v4 bare had 13 safe completions, 4 tip-ups, 4 strikes,
# 42 within 0.85; with 0.12 18 / 1 / 0 / 56; with 0.2 18 / 0 / 0 / 57; the campaign
# 48/48 at the same mean speed with either (docs/training.md, "The speed shield")
SPEED_SHIELD_MARGIN = 0.2
# the speed shield's bank allowance and roughness tightening (x the MPC's calibrated gain;
# :class:`controllers.speed_limiter.SpeedLimiter`), on by default since decision 76: on the
# tuning seeds (the 59 above) 19 safe completions against 18, none above 0.85 against 2;
# on 150 episodes of three generator seeds never tuned on (1000, 4000, 5000) 1 tip-up
# against 2, 1 boom strike against 2, 3 episodes above 0.85 against 5, 49 safe completions
# against 51; the campaign unchanged (48/48, x1.000). 0 turns each off (decision 73's
# shield: ppo(bank_allowance=0,roughness_scale=0)). The roughness term doubled with the
# v6 policy (2026-12-25): on the tuning 59 with 1.0 it reached |LTR| 1.00 on gen_acc_s3_003
# (14 cm bumps on a 27 % side slope; 2.55 s above the limit) and 0.86 on the shipped
# bumps, 29 of the oracle's 35 completed; with 2.0 worst 0.74, 27 of 35 (v4 with 1.0: 0.80,
# 26); the campaign 48/48 at x1.009 of the driver's time (docs/training.md)
SPEED_SHIELD_BANK_ALLOWANCE = 0.05
SPEED_SHIELD_ROUGHNESS = 2.0
SPEED_SHIELD_LEAN_CORRECTION = 0.0
# the speed shield on the MPC's speed profile at the machine, braking at 0.4 m/s^2, without
# the feedback from the estimator's predicted LTR (decision 77; SpeedLimiter's profile_decel
# and prediction_feedback): the worst curvature ahead and the prediction (which over-reads a
# lane change's short arcs) slowed the policy to ~3.5 m/s before lane changes, the speed at
# which the driver's rate-limited pure pursuit overshoots most, and no exit term let it
# drive off the path where a slope turns into a side slope. On the tuning seeds (the 59
# above) 26 safe completions against 19 (18 of the oracle's 20 against 15), x1.104 of the
# oracle's time against x1.137, none above 0.85 either way; on 150 episodes of generator
# seeds 4000, 5000, 6000 1 tip-up against 1, 0 strikes against 0, 2 above 0.85 against 5,
# 55 safe completions against 49. ppo(profile_decel=0,prediction_feedback=true) is decision
# 76's shield
SPEED_SHIELD_PROFILE_DECEL = 0.4
SPEED_SHIELD_PREDICTION_FEEDBACK = False
# the shield's profile with decision 84's line keeping [m] (0: off) and decision 86's exit
# ("line"; "rule": decision 70's counter-steer)
SPEED_SHIELD_LINE_KEEPING = 0.0
SPEED_SHIELD_EXIT_MODEL = "rule"
# the speed floor (decision 88; 0: off): the policy's speed at least this share of the
# shield's admissible speed at the driver's own speed (the shield's cap stays the ceiling),
# in full while the estimator's |LTR_La| and its predicted maximum are 0.1 below
# SPEED_FLOOR_LTR, not at all above it, linearly in between (1: always). The cloned policy
# crawled where its expert had (0.36-0.46 of |LTR| at x1.25-1.46 of the oracle's time on
# the tuning seeds); on the tuning 59 (seeds 7, 3 and the shipped suite) 1.0 / 0.4: 26 of
# the oracle's 35 completed at x1.054 of its time (off: 27 at x1.137), worst |LTR| 0.78
# (0.74), the campaign 48/48 at x0.985 of the driver's time (x1.009); ungated 1.0: 27,
# x1.010, but 1.00 on three; 0.6 ungated 30, x1.111, 0.87 on a 27 % bumpy side slope
SPEED_FLOOR = 1.0
SPEED_FLOOR_LTR = 0.4

# the shipped policies are data of the training package (train/policies/, installed beside
# controllers/); located by path so that controllers/ never imports train/
POLICY_DIR = Path(__file__).resolve().parent.parent / "train" / "policies"


class PolicyFileError(ValueError):
    """A model file is missing or unreadable; the message names it."""


def shipped_policy_path(name: str = "ppo") -> Path:
    return POLICY_DIR / f"{name}.zip"


#: observations added to the env after policies were trained without them (and the date):
#: a model whose input has no names file lacks exactly these (2026-12-16: boom tip heights)
OBS_ADDED_SINCE_V0 = ("boom_tip_left_m", "boom_tip_right_m")


def obs_names_path(model_path: Path) -> Path:
    """``<dir>/<stem>_obs_names.json`` if present, else ``<dir>/obs_names.json``."""
    own = model_path.with_name(f"{model_path.stem}_obs_names.json")
    return own if own.is_file() else model_path.with_name("obs_names.json")


def write_obs_names(run_dir: Path, obs_names) -> Path:
    """Record the observation layout a policy is trained on (read by SB3Controller)."""
    path = Path(run_dir) / "obs_names.json"
    path.write_text(json.dumps(list(obs_names), indent=1))
    return path


def observation_index(model_path: Path, n_model: int, env_names: list[str]) -> np.ndarray | None:
    """Indices of the env observation that the model was trained on, or ``None`` when the
    layouts are the same. The model's layout comes from its names file; without one, the
    pre-2026-12-16 layout (the env's without :data:`OBS_ADDED_SINCE_V0`) is assumed."""
    f = obs_names_path(model_path)
    if f.is_file():
        try:
            names = json.loads(f.read_text())
        except (OSError, ValueError) as e:
            raise PolicyFileError(f"observation names {f} are unreadable: {e}") from None
    else:
        names = [n for n in env_names if n not in OBS_ADDED_SINCE_V0]
    if list(names) == list(env_names):
        return None
    missing = [n for n in names if n not in env_names]
    if missing or len(names) != n_model:
        raise PolicyFileError(
            f"model file {model_path} expects {n_model} observations "
            f"({'names: ' + f.name if f.is_file() else 'no names file'}); the env gives "
            f"{len(env_names)}" + (f", without {missing}" if missing else "")
            + " (obs_mode mismatch?)")
    return np.array([env_names.index(n) for n in names])


def load_sb3_model(p: Path):
    """The PPO or SAC model in the zip ``p``; a :class:`PolicyFileError` naming it if
    missing, not a zip or loadable by neither."""
    from stable_baselines3 import PPO, SAC
    if not p.is_file():
        raise PolicyFileError(f"model file {p} does not exist")
    if not zipfile.is_zipfile(p):
        raise PolicyFileError(f"model file {p} is not a Stable-Baselines3 zip archive")
    errors = []
    for cls in (PPO, SAC):
        try:
            return cls.load(p, device="cpu")
        except Exception as e:  # noqa: BLE001 - try the next algorithm, then report
            errors.append(f"{cls.__name__}: {type(e).__name__}: {e}")
    raise PolicyFileError(f"model file {p} cannot be loaded ({'; '.join(errors)})")


class SB3Controller(TimedController):
    """``SB3Controller(env, model_path, obs_norm_path=None, trained_action_mode="residual")``.

    Acts deterministically (the policy's mean). A policy trained on another observation
    layout gets its own entries, picked by name (:func:`observation_index`). Observations
    are normalised with the
    training run's VecNormalize statistics (``obs_norm.npz``: mean, var, clip_obs, epsilon)
    when given. The policy's action is converted from the mode it was trained in to the
    env's (residual = correction added to ``info["driver_action"]``). Two shields act on
    it, both on by default: the boom guard (``boom_guard_m``: :mod:`controllers.boom_guard`)
    and the speed shield (``speed_shield_margin``, :data:`SPEED_SHIELD_MARGIN`, with its
    ``bank_allowance`` and ``roughness_scale``, on since decision 76, on the MPC's speed
    profile without the prediction's feedback since decision 77 (``profile_decel``,
    ``prediction_feedback``), and the opt-in ``lean_correction``: :func:`make_speed_shield`);
    ``ppo(boom_guard_m=0,speed_shield_margin=0)`` is the bare policy. With the shield, the
    speed floor (``speed_floor``, a share of the shield's admissible speed, gated by
    ``speed_floor_ltr``: :meth:`_floor_share`) keeps the policy from crawling where the
    shield admits more and the machine is calm.
    """

    def __init__(self, env, model_path, obs_norm_path=None, trained_action_mode="residual",
                 boom_guard_m: float = BOOM_GUARD_M,
                 speed_shield_margin: float = SPEED_SHIELD_MARGIN,
                 bank_allowance: float = SPEED_SHIELD_BANK_ALLOWANCE,
                 roughness_scale: float = SPEED_SHIELD_ROUGHNESS,
                 lean_correction: float = SPEED_SHIELD_LEAN_CORRECTION,
                 profile_decel: float = SPEED_SHIELD_PROFILE_DECEL,
                 prediction_feedback: bool = SPEED_SHIELD_PREDICTION_FEEDBACK,
                 line_keeping: float = SPEED_SHIELD_LINE_KEEPING,
                 exit_model: str = SPEED_SHIELD_EXIT_MODEL,
                 speed_floor: float = SPEED_FLOOR,
                 speed_floor_ltr: float = SPEED_FLOOR_LTR):
        super().__init__(env)
        self.boom_guard_m = check_guard_m(boom_guard_m)
        self.speed_floor = check_speed_floor(speed_floor)
        self.speed_floor_ltr = check_speed_floor(speed_floor_ltr, "speed_floor_ltr")
        self.speed_shield = make_speed_shield(env, speed_shield_margin, bank_allowance,
                                              roughness_scale, lean_correction, profile_decel,
                                              prediction_feedback, line_keeping, exit_model)
        check_floor_inputs(self.speed_floor, self.speed_floor_ltr, self.speed_shield,
                           self.ctx.obs_index)
        p = Path(model_path)
        self.model = load_sb3_model(p)
        n_model = int(np.prod(self.model.observation_space.shape))
        env_names = list(self.ctx.obs_names)
        self.obs_index = None
        if self.model.observation_space.shape != env.observation_space.shape or (
                obs_names_path(p).is_file()):
            if not env_names:
                raise PolicyFileError(f"model file {p} expects observations of shape "
                                      f"{self.model.observation_space.shape}, the env gives "
                                      f"{env.observation_space.shape} (obs_mode mismatch?)")
            self.obs_index = observation_index(p, n_model, env_names)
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

    def reset(self, *, seed=None, env_info=None) -> None:
        super().reset(seed=seed, env_info=env_info)
        if self.speed_shield is not None:
            self.speed_shield.reset(seed=seed, env_info=env_info)

    @classmethod
    def from_pretrained(cls, env, name: str = "ppo", **shields) -> "SB3Controller":
        """The policy shipped in the package (``train/policies/<name>.zip``); ``shields``:
        ``boom_guard_m``, ``speed_shield_margin``, ``bank_allowance``, ``roughness_scale``,
        ``lean_correction``, ``profile_decel``, ``prediction_feedback``, ``line_keeping``,
        ``exit_model``, ``speed_floor``, ``speed_floor_ltr``."""
        p = shipped_policy_path(name)
        norm = p.with_name(f"{name}_obs_norm.npz")
        return cls(env, p, norm if norm.is_file() else None, "residual", **shields)

    def _floor_share(self, obs) -> float:
        """The speed floor's share of the admissible speed in this state: ``speed_floor``
        while the estimated and predicted |LTR| are 0.1 below ``speed_floor_ltr``, 0 above."""
        if self.speed_floor_ltr >= 1.0:
            return self.speed_floor
        ix = self.ctx.obs_index
        ltr = max(abs(float(obs[ix["ltr_la_est"]])), float(obs[ix["ltr_pred_max"]]))
        return self.speed_floor * min(max((self.speed_floor_ltr - ltr) / 0.1, 0.0), 1.0)

    def _act(self, obs, info):
        o = np.asarray(obs, dtype=np.float32)
        if self.obs_index is not None:
            o = o[self.obs_index]
        if self.norm is not None:
            mean, var, clip, eps = self.norm
            o = np.clip((o - mean) / np.sqrt(var + eps), -clip, clip).astype(np.float32)
        a, _ = self.model.predict(o, deterministic=True)
        a = np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0)
        driver = np.asarray(info["driver_action"], dtype=np.float64)
        if self.boom_guard_m <= 0.0 and self.speed_shield is None:
            return ActionMap.convert(a, driver, self.trained_action_mode, self.ctx.action_mode)
        absolute = ActionMap.convert(a, driver, self.trained_action_mode, "absolute")
        if self.boom_guard_m > 0.0:       # the shield: the policy's boom through the guard
            absolute[2] = guarded_boom_action(absolute[2], obs, self.ctx.obs_index, self.ctx,
                                              self.boom_guard_m)
        if self.speed_shield is not None:  # its speed no faster than the limiter admits
            acts = self.ctx.actions
            v_mps = acts.speed_mps(absolute[0])
            if self.speed_floor > 0.0:     # at least a share of the shield's speed
                v_top = max(v_mps, acts.speed_mps(driver[0]), 0.0)
                v_adm = self.speed_shield.admissible_speed_now(obs, v_top)
                v_mps = min(max(v_mps, self._floor_share(obs) * v_adm), v_adm)
            else:
                v_mps = min(v_mps, self.speed_shield.admissible_speed_now(obs, max(v_mps, 0.0)))
            absolute[0] = acts.norm_speed(v_mps)
        return ActionMap.convert(absolute, driver, "absolute", self.ctx.action_mode)


def check_speed_floor(value, name: str = "speed_floor") -> float:
    """``speed_floor`` (a share of the shield's admissible speed) or ``speed_floor_ltr``
    (an LTR) in [0, 1]; else a ``ValueError`` naming ``name``."""
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
          and math.isfinite(value) and 0.0 <= value <= 1.0)
    if not ok:
        raise ValueError(f"{name} = {value!r} is outside the allowed range [0, 1]")
    return float(value)


def check_floor_inputs(speed_floor: float, speed_floor_ltr: float, shield, obs_index) -> None:
    """The speed floor's gate reads the estimator. (The floor is a share of the shield's
    speed: with the shield off, ``speed_shield_margin=0``, it is off too, as the shield's
    other parameters.)"""
    if (shield is not None and speed_floor > 0.0 and speed_floor_ltr < 1.0
            and "ltr_pred_max" not in obs_index):
        raise ValueError(f"speed_floor_ltr = {speed_floor_ltr!r} reads the estimator's LTR: "
                         "it needs an observation with it (obs_mode 'estimator' or "
                         "'privileged'; or speed_floor_ltr=1)")


def make_speed_shield(env, margin: float, bank_allowance: float = 0.0,
                      roughness_scale: float = 0.0, lean_correction: float = 0.0,
                      profile_decel: float = 0.0, prediction_feedback: bool = True,
                      line_keeping: float = 0.0, exit_model: str = "rule"):
    """The speed shield of a learned policy: ``margin`` > 0 caps its speed command at the
    speed limiter's admissible speed with that margin below the cost's LTR limit
    (:meth:`controllers.speed_limiter.SpeedLimiter.admissible_speed_now`: the steady turn
    at the worst curvature ahead on the measured bank, and the estimator's prediction);
    where the bank alone is above the target it stops the machine, unless
    ``bank_allowance`` > 0 lets the turn add that much to the bank's LTR (up to the
    limiter's ceiling); ``roughness_scale`` > 0 adds the MPC's roughness tightening;
    ``profile_decel`` > 0 takes the MPC's speed profile at the machine instead of the
    steady turn at the worst curvature; ``prediction_feedback`` false drops the cap from
    the estimator's predicted LTR; ``line_keeping`` [m] > 0 and ``exit_model="line"`` bound
    that profile by the driver's simulated line (decisions 84, 86). ``margin`` 0: none."""
    margin = float(margin)
    if not (np.isfinite(margin) and margin >= 0.0):
        raise ValueError(f"speed_shield_margin = {margin!r} must be >= 0 (0: no shield)")
    if margin == 0.0:
        return None
    from .speed_limiter import SpeedLimiter
    # every option is checked by the limiter under its own name (the margin as the shield's)
    return SpeedLimiter(env, margin=margin, bank_allowance=bank_allowance,
                        roughness_scale=roughness_scale, lean_correction=lean_correction,
                        profile_decel=profile_decel, prediction_feedback=prediction_feedback,
                        line_keeping=line_keeping, exit_model=exit_model,
                        margin_name="speed_shield_margin")
