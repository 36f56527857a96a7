"""Controller spec strings -> controllers: the built-in names, ``mpc(key=value,...)``,
``speed_limiter(...)`` / ``ppo(boom_guard_m=...)``, ``sb3(RUN_DIR)`` and
``package.module:Class`` plug-ins (what ``rollover-gym bench
--controllers`` takes)."""

from __future__ import annotations

import importlib
import importlib.util
import inspect
from pathlib import Path

from .boom_guard import check_guard_m

BUILTIN_CONTROLLERS = ("driver", "speed_limiter", "mpc", "mpc_filter", "ppo", "oracle",
                       "mpc_keep")
# built in, not in the default list: the oracle searches offline; mpc_keep is the MPC with
# path keeping (docs/controllers.md: measured, not yet the default, decision 56)
OPT_IN_CONTROLLERS = ("oracle", "mpc_keep")
# mpc_keep = mpc(path_keeping=true,path=2,boom_clearance=true,spread_mode=excess,
# steering=free,speed_profile=0,lean_correction=0): the variant as measured (before the
# MPC's default took the steering priority and the speed profile, decision 64, and the
# estimator's bank, decision 92: with it the road U-turn's true |LTR| reached 0.82)
MPC_KEEP_OPTIONS = dict(path_keeping=True, boom_clearance=True, spread_mode="excess",
                        weights={"path": 2.0}, steering="free", speed_profile=0.0,
                        lean_correction=0.0)


class ControllerSpecError(ValueError):
    """A bad controller (or estimator) spec; the message names it and what is allowed."""


def split_specs(text: str) -> list[str]:
    """``"driver,mpc(horizon_s=2,margin=0.15),ppo"`` -> the three specs: commas inside
    parentheses belong to a spec (what ``tune-mpc`` prints can be pasted)."""
    specs, depth, cur = [], 0, []
    for ch in text:
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
            if depth < 0:
                raise ControllerSpecError(f"controllers {text!r}: a ')' without its '('")
        if ch == "," and depth == 0:
            specs.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    if depth != 0:
        raise ControllerSpecError(f"controllers {text!r}: a '(' without its ')'")
    specs.append("".join(cur).strip())
    return [s for s in specs if s]


def import_spec(spec: str, what: str):
    if ":" not in spec:
        raise ControllerSpecError(f"{what} {spec!r}: expected a built-in name or 'package.module:Class'")
    mod, _, name = spec.partition(":")
    try:
        return getattr(importlib.import_module(mod), name)
    except (ImportError, AttributeError) as e:
        raise ControllerSpecError(f"{what} {spec!r} cannot be imported: {e}") from None


def available_controllers() -> list[str]:
    """The built-in controller names a default bench runs (``ppo`` only when its policy
    ships; the ``oracle`` is built in but opt-in: name it)."""
    names = ["driver", "speed_limiter", "mpc", "mpc_filter"]
    try:
        from .sb3 import shipped_policy_path
        if shipped_policy_path("ppo").is_file():
            names.append("ppo")
    except ImportError:
        pass
    return names


def parse_mpc_spec(spec: str) -> tuple[str, dict]:
    """``mpc(horizon_s=3,margin=0.1,steer=500,solver=fatrop,compiled=true)`` -> ("mpc",
    kwargs); weight names (speed, steer, boom, path, rate, slack) go to ``weights``."""
    from .mpc import MPCWeights
    name, _, rest = spec.partition("(")
    if not rest.endswith(")"):
        raise ControllerSpecError(f"controller {spec!r}: expected name(key=value,...)")
    kw: dict = {}
    weights: dict = {}
    for item in filter(None, rest[:-1].split(",")):
        k, eq, v = item.partition("=")
        if not eq:
            raise ControllerSpecError(f"controller {spec!r}: {item!r} is not key=value")
        k = k.strip()
        flags = ("terrain_preview", "path_preview", "disturbance_feedback", "compiled",
                 "path_keeping", "boom_clearance", "steered_profile")
        try:
            if k in ("solver", "qpsol", "bias_mode", "spread_mode", "steering", "diagonal_tube",
                     "exit_model"):
                val = v.strip()
            elif k in flags:
                if v.strip().lower() not in ("true", "false"):
                    raise ValueError
                val = v.strip().lower() == "true"
            else:
                val = float(v)
        except ValueError:
            raise ControllerSpecError(f"controller {spec!r}: {k} = {v!r} is not a "
                             f"{'boolean' if k in flags else 'number'}") from None
        if k in ("max_iter", "pin_max_iter"):
            val = int(val)
        (weights if k in MPCWeights.__dataclass_fields__ else kw)[k] = val
    if weights:
        kw["weights"] = weights
    from .mpc import MPCController
    allowed = set(inspect.signature(MPCController).parameters) - {"env", "wrap",
                                                                  "ipopt_options"}
    unknown = set(kw) - allowed
    if unknown:
        raise ControllerSpecError(f"controller {spec!r}: unknown parameter(s) {sorted(unknown)}; "
                         f"allowed: {sorted(allowed - {'weights'})} and the weights "
                         f"{sorted(MPCWeights.__dataclass_fields__)}")
    return name, kw


# the numeric parameters of the other built-ins with parameters (name(key=value,...))
SIMPLE_PARAMETERS = {"speed_limiter": {"margin": float, "iterations": int,
                                       "boom_guard_m": float, "bank_allowance": float,
                                       "roughness_scale": float, "lean_correction": float,
                                       "profile_decel": float, "prediction_feedback": bool,
                                       "line_keeping": float, "exit_model": str},
                     "ppo": {"boom_guard_m": float, "speed_shield_margin": float,
                             "bank_allowance": float, "roughness_scale": float,
                             "lean_correction": float, "profile_decel": float,
                             "prediction_feedback": bool, "line_keeping": float,
                             "exit_model": str, "speed_floor": float, "speed_floor_ltr": float},
                     "oracle": {"completion": bool, "tramline_m": float, "min_speed_mps": float,
                                "tol_mps": float}}


def parse_simple_spec(spec: str) -> tuple[str, dict]:
    """``speed_limiter(margin=0.1,boom_guard_m=0)`` / ``ppo(boom_guard_m=0)`` -> (name,
    kwargs), each value a number of the parameter's type, the names checked."""
    name, _, rest = spec.partition("(")
    allowed = SIMPLE_PARAMETERS.get(name)
    if allowed is None or not rest.endswith(")"):
        raise ControllerSpecError(f"controller {spec!r}: expected name(key=value,...) for one "
                                  f"of {sorted(SIMPLE_PARAMETERS) + ['mpc', 'mpc_filter']}")
    kw = {}
    for item in filter(None, rest[:-1].split(",")):
        k, eq, v = (x.strip() for x in item.partition("="))
        if not eq or k not in allowed:
            raise ControllerSpecError(f"controller {spec!r}: {item!r}; allowed: "
                                      f"{sorted(allowed)} (key=value)")
        if allowed[k] is bool:
            if v.lower() not in ("true", "false"):
                raise ControllerSpecError(f"controller {spec!r}: {k} = {v!r} is not a "
                                          "boolean (true or false)")
            kw[k] = v.lower() == "true"
            continue
        if allowed[k] is str:
            kw[k] = v
            continue
        try:
            val = float(v)
            if allowed[k] is int and not val.is_integer():
                raise ValueError
        except ValueError:
            raise ControllerSpecError(f"controller {spec!r}: {k} = {v!r} is not "
                                      f"{'an integer' if allowed[k] is int else 'a number'}") from None
        kw[k] = int(val) if allowed[k] is int else val
    from .sb3 import check_speed_floor
    from .speed_limiter import (check_bank_allowance, check_exit_model, check_lean_correction,
                                check_line_keeping, check_profile_decel, check_roughness_scale)
    checks = {"boom_guard_m": check_guard_m,
              "speed_floor": check_speed_floor,
              "speed_floor_ltr": lambda v: check_speed_floor(v, "speed_floor_ltr"),
              "speed_shield_margin": check_shield_margin,
              "bank_allowance": check_bank_allowance, "roughness_scale": check_roughness_scale,
              "lean_correction": check_lean_correction, "profile_decel": check_profile_decel,
              "line_keeping": check_line_keeping, "exit_model": check_exit_model}
    try:                        # each option's range before any env exists (its own name)
        for key, check in checks.items():
            if key in kw:
                check(kw[key])
        if name == "oracle":
            from .oracle import check_oracle_options
            check_oracle_options(**{k: v for k, v in kw.items() if k != "completion"})
    except ValueError as e:
        raise ControllerSpecError(f"controller {spec!r}: {e}") from None
    return name, kw


def check_shield_margin(margin: float) -> None:
    """``ppo(speed_shield_margin=m)``: 0 (off) or a margin that leaves an admissible LTR
    above 0.05 below the default cost limit (as the speed limiter's own check)."""
    from rollover_gym.envs.config import CostConfig
    limit = CostConfig().ltr_limit
    if not (margin == 0.0 or 0.0 < margin < limit - 0.05):
        raise ValueError(f"speed_shield_margin = {margin!r}: allowed 0 (off) or "
                         f"(0, {limit - 0.05:.2f}) below the cost's LTR limit {limit}")


def sb3_spec_paths(spec: str) -> tuple[Path, Path | None]:
    """``sb3(RUN_DIR)`` or ``sb3(model.zip)`` -> (model zip, obs_norm.npz or None): a policy
    trained by ``train.train`` / ``train.imitation`` (its run directory)."""
    inner = spec[len("sb3("):-1].strip()
    if not spec.endswith(")") or not inner:
        raise ControllerSpecError(f"controller {spec!r}: expected sb3(RUN_DIR) or sb3(MODEL.zip)")
    p = Path(inner)
    model = p / "final_model.zip" if p.is_dir() else p
    if not model.is_file():
        raise ControllerSpecError(f"controller {spec!r}: no model file {model}")
    norm = model.parent / "obs_norm.npz"
    return model, norm if norm.is_file() else None


def check_controller(spec: str) -> None:
    if spec.startswith("sb3("):
        sb3_spec_paths(spec)
        if importlib.util.find_spec("stable_baselines3") is None:
            raise ControllerSpecError(f"controller {spec!r}: stable-baselines3 is not installed "
                             "(pip install 'rollover_gym[train]')")
        return
    if "(" in spec and spec.partition("(")[0] in SIMPLE_PARAMETERS:
        parse_simple_spec(spec)
        return
    if "(" in spec:
        if spec.partition("(")[0] not in ("mpc", "mpc_filter"):
            raise ControllerSpecError(f"controller {spec!r}: parameters are for mpc, "
                                      f"mpc_filter and {', '.join(SIMPLE_PARAMETERS)} only")
        name, kw = parse_mpc_spec(spec)
        from rollover_gym.envs.config import CostConfig
        from rollover_gym.params import MachineParams

        from .mpc import MPCController
        try:     # the ranges, before any episode (the run's config may change the limit)
            MPCController.check_options(CostConfig().ltr_limit, MachineParams(), **kw)
        except ValueError as e:
            raise ControllerSpecError(f"controller {spec!r}: {e}") from None
        return
    if spec in BUILTIN_CONTROLLERS:
        if spec not in available_controllers() and spec not in OPT_IN_CONTROLLERS:
            raise ControllerSpecError(f"controller {spec!r} is not available here (no shipped policy "
                             "or stable-baselines3 missing)")
        return
    if ":" not in spec:
        raise ControllerSpecError(f"controller {spec!r} is unknown; built-in: "
                         f"{available_controllers()}, or 'package.module:Class'")
    import_spec(spec, "controller")


def make_controller(spec: str, env):
    """A Controller for ``env`` from a built-in name or an import path."""
    from . import DriverOnly, MPCController, SpeedLimiter
    if spec.startswith("sb3("):
        from .sb3 import SB3Controller
        return SB3Controller(env, *sb3_spec_paths(spec))
    if "(" in spec and spec.partition("(")[0] in SIMPLE_PARAMETERS:
        name, kw = parse_simple_spec(spec)
        if name == "speed_limiter":
            return SpeedLimiter(env, **kw)
        if name == "oracle":
            from .oracle import OracleController
            return OracleController(env, **kw)
        from .sb3 import SB3Controller
        return SB3Controller.from_pretrained(env, "ppo", **kw)
    if "(" in spec:
        name, kw = parse_mpc_spec(spec)
        wrap = DriverOnly(env) if name == "mpc_filter" else None
        return MPCController(env, wrap=wrap, **kw)
    if spec == "driver":
        return DriverOnly(env)
    if spec == "speed_limiter":
        return SpeedLimiter(env)
    if spec == "oracle":
        from .oracle import OracleController
        return OracleController(env)
    if spec == "mpc":
        return MPCController(env)
    if spec == "mpc_filter":
        return MPCController(env, wrap=DriverOnly(env))
    if spec == "mpc_keep":
        return MPCController(env, **MPC_KEEP_OPTIONS)
    if spec == "ppo":
        from .sb3 import SB3Controller
        return SB3Controller.from_pretrained(env, "ppo")
    return import_spec(spec, "controller")(env)
