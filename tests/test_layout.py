"""The package's layout: the layering of the imports, no import cycle, and the size limits.

Layers, lowest first (a module may import its own layer and those below, never above)::

    0 estimator/                       the LTR estimator: nothing of the project
    1 rollover_gym.params / checks / surfaces / paths   machine data and checks
    2 rollover_gym (its __init__), rollover_gym.sim      the simulator
    3 rollover_gym.scenarios          the suites
    4 rollover_gym.envs, rollover_gym.wrappers (+ the one-release aliases env / config / vector)
    5 controllers/                     preventers
    6 train/                           learned preventers' training
    7 rollover_gym.lab                 experiments on the simulator
    8 rollover_gym.bench               the benchmark: the only user of controllers + train
    9 rollover_gym.cli                 the command line

The static parse sees imports inside functions too (a lazy import is still a dependency).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("estimator", "rollover_gym", "controllers", "train")
MAX_FILE_LINES = 430          # "about 400": the longest room today is 425 lines
MAX_FUNCTION_LINES = 60
# justified exceptions (each says why in a comment at the function)
LONG_FUNCTIONS = {
    "rollover_gym/sim/tyres.py::_apply_tyre_forces",   # the 240 Hz per-wheel loop, inline
    "controllers/mpc/model.py::_build",                 # the NLP's stage, read in one place
}


def layer(module: str) -> int:
    """The layer of a dotted module name (see the module docstring)."""
    parts = module.split(".")
    top = parts[0]
    if top == "estimator":
        return 0
    if top == "controllers":
        return 5
    if top == "train":
        return 6
    assert top == "rollover_gym", module
    sub = parts[1] if len(parts) > 1 else ""
    return {"params": 1, "checks": 1, "surfaces": 1, "paths": 1, "": 2, "sim": 2,
            "scenarios": 3, "envs": 4, "env": 4, "config": 4, "vector": 4, "wrappers": 4,
            "lab": 7,
            "bench": 8, "cli": 9}[sub]


def module_files() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            rel = p.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


def imports_of(module: str, path: Path) -> set[str]:
    """Project modules imported by ``module`` (absolute and relative, resolved)."""
    is_pkg = path.name == "__init__.py"
    base = module.split(".") if is_pkg else module.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base[:len(base) - (node.level - 1)]
                target = ".".join(anchor + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [target] + [f"{target}.{a.name}" for a in node.names]
        else:
            continue
        for n in names:
            if n.split(".")[0] in PACKAGES:
                found.add(n)
    return found


def resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The longest known module prefix of an imported dotted name."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in modules:
            return cand
    return None


def graph() -> dict[str, set[str]]:
    modules = module_files()
    g = {}
    for mod, path in modules.items():
        g[mod] = {r for n in imports_of(mod, path) if (r := resolve(n, modules)) and r != mod}
    return g


def test_no_module_imports_a_higher_layer():
    bad = [f"{m} (layer {layer(m)}) imports {d} (layer {layer(d)})"
           for m, deps in graph().items() for d in sorted(deps) if layer(d) > layer(m)]
    assert not bad, "\n".join(bad)


def test_the_layer_rule_sees_a_violation():
    """The check itself: a simulator module importing the env would be caught."""
    assert layer("rollover_gym.envs.env") > layer("rollover_gym.sim.world")
    assert layer("controllers.mpc") > layer("rollover_gym.envs.actions")
    assert layer("train.train") > layer("controllers.sb3")
    assert layer("rollover_gym.bench.runner") > layer("train.train")


def _cycle(g: dict[str, set[str]]) -> list[str] | None:
    """One import cycle among the package modules, or None. A package's ``__init__``
    re-exporting its own submodules is not a cycle (the submodule is not above it)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def inside(child: str, parent: str) -> bool:
        return child.startswith(parent + ".")

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for d in g.get(m, ()):
            if inside(m, d):        # a submodule importing its package (the __init__)
                continue
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state and (c := visit(d)):
                return c
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(g):
        if m not in state and (c := visit(m)):
            return c
    return None


def test_no_import_cycle():
    cyc = _cycle(graph())
    assert cyc is None, " -> ".join(cyc)


def test_the_cycle_check_finds_one():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def _sources():
    return [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_file_and_function_sizes(path: Path):
    src = path.read_text(encoding="utf-8")
    n = len(src.splitlines())
    assert n <= MAX_FILE_LINES, f"{path.relative_to(ROOT)}: {n} lines (max {MAX_FILE_LINES})"
    rel = path.relative_to(ROOT).as_posix()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            if f"{rel}::{node.name}" in LONG_FUNCTIONS:
                continue
            assert length <= MAX_FUNCTION_LINES, (
                f"{rel}:{node.lineno} {node.name}: {length} lines (max {MAX_FUNCTION_LINES})")


def test_public_api_and_aliases():
    """The public API of DESIGN and the one-release aliases still import."""
    import warnings

    import gymnasium as gym

    from rollover_gym import ENV_ID, Command, SimConfig, SprayerSim, TerrainConfig  # noqa: F401
    assert ENV_ID == "rollover_gym:SprayerRollover-v0"
    assert gym.spec("SprayerRollover-v0").entry_point == "rollover_gym.envs.env:SprayerRolloverEnv"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from rollover_gym.config import EnvConfig
        from rollover_gym.env import SprayerRolloverEnv
        from rollover_gym.vector import make_vector_env  # noqa: F401
        from train.sb3_controller import SB3Controller
    from controllers.sb3 import SB3Controller as New
    from rollover_gym.envs import EnvConfig as NewConfig
    from rollover_gym.envs import SprayerRolloverEnv as NewEnv
    assert (SB3Controller, EnvConfig, SprayerRolloverEnv) == (New, NewConfig, NewEnv)


def test_every_package_is_in_the_wheel():
    """pyproject's explicit package list names every folder with an __init__.py (a
    forgotten one installs from a checkout but is missing from the wheel)."""
    tomllib = pytest.importorskip("tomllib")
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for pkg in PACKAGES
             for p in (ROOT / pkg).rglob("__init__.py")}
    assert found <= listed, f"missing from pyproject packages: {sorted(found - listed)}"
