"""rollover_gym.vector: the low-latency AsyncVectorEnv worker steps exactly like
SyncVectorEnv (same seeds, same actions -> bit-identical observations, rewards, infos)."""

import gymnasium as gym
import numpy as np
import pytest

from rollover_gym.envs.vector import ENV_ID, make_vector_env


def _trace(venv, actions):
    obs, info = venv.reset(seed=[3, 4])
    out = [(obs, info["ltr_la_true"])]
    for a in actions:
        obs, r, term, trunc, info = venv.step(a)
        out.append((obs, r, term, trunc, info["ltr_la_true"], info["cost"]))
    venv.close()
    return out


def test_low_latency_worker_matches_sync_vector_env():
    actions = np.zeros((40, 2, 3), np.float32)
    actions[:, 0, 0], actions[:, 1, 1] = 0.2, -0.3
    fast = _trace(make_vector_env(2, low_latency=True, scenario="smoke_uturn",
                                  action_mode="residual"), actions)
    sync = _trace(gym.vector.SyncVectorEnv(
        [lambda: gym.make(ENV_ID, scenario="smoke_uturn", action_mode="residual")] * 2), actions)
    for a, b in zip(fast, sync):
        for x, y in zip(a, b):
            assert np.array_equal(x, y)


def test_low_latency_worker_reports_env_errors():
    venv = make_vector_env(1, low_latency=True, scenario="smoke_uturn")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.full((1, 3), np.nan, np.float32))
    venv.close()


@pytest.mark.parametrize("kwargs, match", [({"num_envs": 0}, "num_envs"),
                                           ({"num_envs": 2, "spin_s": -1.0}, "spin_s"),
                                           ({"num_envs": 2, "spin_s": 1.0}, "spin_s")])
def test_make_vector_env_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_vector_env(**kwargs)


def test_a_script_without_the_main_guard_gets_a_clear_error(tmp_path):
    """Issue 18: spawned workers re-import the script; without `if __name__ == "__main__":`
    the user gets an error that names the guard (not multiprocessing's bootstrap error)."""
    import subprocess
    import sys
    script = tmp_path / "noguard.py"
    script.write_text("from rollover_gym.envs.vector import make_vector_env\n"
                      "venv = make_vector_env(2, scenario='smoke_static')\nvenv.close()\n")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       timeout=240, cwd=tmp_path)
    assert r.returncode != 0
    assert 'if __name__ == "__main__":' in r.stderr and "RuntimeError" in r.stderr.splitlines()[-1]


# --- issue 15.4: several envs per worker, one message per worker and step ---------------

def _trace3(venv, actions, seeds=(3, 4, 5)):
    obs, info = venv.reset(seed=list(seeds))
    out = [(obs, info["ltr_la_true"])]
    for a in actions:
        obs, r, term, trunc, info = venv.step(a)
        out.append((obs, r, term, trunc, info["ltr_la_true"], info["cost"], info["_cost"]))
    venv.close()
    return out


@pytest.mark.parametrize("info_keys, main_slice", [(None, False), (("cost", "ltr_la_true"), False),
                                                  (("cost", "ltr_la_true"), True)])
def test_batched_vector_env_matches_sync_vector_env_across_an_autoreset(info_keys, main_slice):
    """3 envs on 2 workers (2 + 1) step bit for bit like SyncVectorEnv, including the
    autoreset after an episode ends (smoke_static ends after its time limit); with
    ``info_keys`` (the envs' infos filtered in the workers) the named entries the same;
    with ``main_slice`` (the first 2 envs stepped by this process) the same again."""
    from rollover_gym.envs.batched import make_batched_vector_env
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (110, 3, 3)).astype(np.float32)
    kw = dict(scenario="smoke_static", action_mode="residual")
    fast = _trace3(make_batched_vector_env(3, num_workers=2, info_keys=info_keys,
                                           main_slice=main_slice, **kw), actions)
    sync = _trace3(gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID, **kw)] * 3), actions)
    assert any(np.any(s[2] | s[3]) for s in sync[1:]), "no episode ended: autoreset untested"
    for a, b in zip(fast, sync):
        for x, y in zip(a, b):
            assert np.array_equal(x, y)


@pytest.mark.parametrize("main_slice", [False, True])
def test_batched_vector_env_sends_only_the_requested_info_and_reraises_env_errors(main_slice):
    from rollover_gym.envs.batched import make_batched_vector_env
    venv = make_batched_vector_env(2, num_workers=2, info_keys=("cost",), scenario="smoke_uturn",
                                   main_slice=main_slice)
    try:
        obs, info = venv.reset(seed=0)
        assert obs.shape == (2,) + venv.single_observation_space.shape
        _, _, _, _, info = venv.step(np.zeros((2, 3), np.float32))
        assert set(info) == {"cost", "_cost"} and info["cost"].shape == (2,)
        with pytest.raises(ValueError, match="finite"):
            venv.step(np.full((2, 3), np.nan, np.float32))
        bad = np.zeros((2, 3), np.float32)
        bad[1] = np.nan                      # only the worker's env: its error, re-raised
        with pytest.raises(ValueError, match="finite"):
            venv.step(bad)
        assert len(venv.call("scenario")) == 2       # both slices still answer
    finally:
        venv.close()


@pytest.mark.parametrize("kwargs, match", [({"num_envs": 0}, "num_envs"),
                                           ({"num_envs": 2, "num_workers": 3}, "num_workers"),
                                           ({"num_envs": 2, "spin_s": 1.0}, "spin_s")])
def test_make_batched_vector_env_rejects_bad_arguments(kwargs, match):
    from rollover_gym.envs.batched import make_batched_vector_env
    with pytest.raises(ValueError, match=match):
        make_batched_vector_env(**kwargs)


def test_merge_infos_masks_keys_a_worker_lacks():
    from rollover_gym.envs.batched import merge_infos
    a = {"x": np.array([1.0, 2.0]), "_x": np.array([True, True])}
    b = {"y": np.array(["s"], object), "_y": np.array([True])}
    m = merge_infos([a, b], [2, 1])
    assert m["x"].tolist() == [1.0, 2.0, 0.0] and m["_x"].tolist() == [True, True, False]
    assert m["y"].tolist() == [None, None, "s"] and m["_y"].tolist() == [False, False, True]
