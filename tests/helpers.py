"""Shared test helpers (imported by the test modules; tests/ is on sys.path)."""

from __future__ import annotations

import numpy as np


def controller_actions(env, ctl, seed: int, steps: int) -> np.ndarray:
    """Reset env and controller with ``seed``, then let the controller act for up to
    ``steps`` steps (stopping at the episode's end); the actions it took, one per row."""
    obs, info = env.reset(seed=seed)
    ctl.reset(seed=seed, env_info=info)
    acts = []
    for _ in range(steps):
        a = ctl.act(obs, info)
        acts.append(a)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    return np.array(acts)


def quick_smoke_bench(main, out, controllers: str, *extra: str) -> int:
    """``rollover-gym bench`` on the smoke suite, --quick, one worker, no progress bar."""
    return main(["bench", "--suite", "smoke", "--quick", "--workers", "1", "--controllers",
                 controllers, *extra, "--out", str(out), "--no-progress"])
