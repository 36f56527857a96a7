"""What the ``bench`` command line reads from files: the recorded options of a run to
resume, a fault schedule, a partial environment config (each a :class:`BenchError` naming
the file on a problem)."""

from __future__ import annotations

import json
from pathlib import Path

from .errors import BenchError


def resume_arguments(folder: str) -> dict:
    """The options of the run recorded in ``folder/manifest.json`` (for --resume)."""
    try:
        return json.loads((Path(folder) / "manifest.json").read_text(encoding="utf-8"))["arguments"]
    except (OSError, ValueError, KeyError, TypeError):
        raise BenchError(f"--resume {folder!r}: no readable manifest.json of an earlier run "
                         "there") from None


def _read_yaml(path: str, flag: str):
    import yaml

    from ..params import ParameterError, read_yaml_text
    try:
        return yaml.safe_load(read_yaml_text(Path(path), f"{flag} file"))
    except (ParameterError, yaml.YAMLError) as e:
        raise BenchError(f"{flag} {path}: {e}") from None


def read_faults(path: str) -> list:
    """The ``--sensor-faults`` file's list."""
    data = _read_yaml(path, "--sensor-faults")
    if not isinstance(data, list):
        raise BenchError(f"--sensor-faults {path}: must hold a YAML list of faults")
    return data


def read_env_config(path: str) -> dict:
    """The ``--env-config`` file's mapping (a partial :class:`EnvConfig`; checked by
    :func:`rollover_gym.bench.check_env_config` before any episode runs)."""
    data = _read_yaml(path, "--env-config")
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise BenchError(f"--env-config {path}: must hold a YAML mapping of config sections "
                         "(e.g. 'estimator: {offset_correction: suspension}')")
    return data
