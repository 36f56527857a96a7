"""Locate the packaged machine description (works after editable and wheel installs)."""

from __future__ import annotations

from pathlib import Path

_WHEEL_ASSETS = Path(__file__).resolve().parent / "assets"
_SOURCE_ASSETS = Path(__file__).resolve().parent.parent / "assets"


def assets_dir() -> Path:
    """The folder holding ``sprayer.urdf``.

    A wheel ships the repository's ``assets/`` as the package data ``rollover_gym.assets``;
    an editable install (or a source checkout on ``sys.path``) reads the repository folder.
    """
    if (_WHEEL_ASSETS / "sprayer.urdf").is_file():
        return _WHEEL_ASSETS
    if (_SOURCE_ASSETS / "sprayer.urdf").is_file():
        return _SOURCE_ASSETS
    raise FileNotFoundError("sprayer.urdf not found in the installed package nor in the source "
                            f"tree ({_SOURCE_ASSETS}); reinstall rollover-gym")


def urdf_path() -> Path:
    return assets_dir() / "sprayer.urdf"
