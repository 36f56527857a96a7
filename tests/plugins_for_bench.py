"""Plug-ins used by test_bench: a user's controller, a failing one, a user's estimator."""

import numpy as np

from controllers.base import TimedController


class HalfSpeed(TimedController):
    """A user's preventer: the driver at half speed (absolute mode)."""

    def _act(self, obs, info):
        a = np.asarray(info["driver_action"], dtype=float).copy()
        a[0] = 0.5 * (a[0] + 1.0) - 1.0
        return a


class Exploding(TimedController):
    def _act(self, obs, info):
        raise RuntimeError("boom: this controller always fails")


class ZeroEstimator:
    """A user's estimator: always says LTR = 0 (scored against the truth)."""

    def __init__(self, env):
        self.calls = 0

    def reset(self):
        self.calls = 0

    def update(self, meas: dict):
        self.calls += 1
        return {"ltr_la": 0.0, "ltr_lo": 0.0}


class NoStats:
    """A minimal user controller: the driver, and ``stats()`` with no keys at all."""

    def __init__(self, env):
        self.env = env

    def reset(self, *, seed=None, env_info=None):
        pass

    def act(self, obs, info):
        return np.asarray(info["driver_action"], dtype=np.float32)

    def stats(self):
        return {}


class Sleepy(TimedController):
    """A plug-in that blocks: 5 s per step."""

    def _act(self, obs, info):
        import time
        time.sleep(5.0)
        return np.asarray(info["driver_action"], dtype=float)


class SometimesNaNEstimator:
    """A user's estimator that fails every 10th update (returns NaN)."""

    def __init__(self, env):
        self.calls = 0

    def update(self, meas: dict):
        self.calls += 1
        bad = self.calls % 10 == 0
        return {"ltr_la": float("nan") if bad else 0.0, "ltr_lo": 0.0}
