"""The MPC's NLP functions compiled to C once per machine (``MPCController(compiled=True)``).

CasADi evaluates the NLP's functions (objective, constraints, their Jacobian and the
Lagrangian's Hessian) in its SX virtual machine: 40-50 % of a fatrop solve here. Its own
``jit`` option compiles them again at every construction (24 s at -O1 on this problem, far
more at -O2). Instead the solver's dependencies are generated as C (``generate_dependencies``,
0.3 s), the source is hashed (the problem's hash: model, horizon, weights and limits are all
in it; with the CasADi version and the compiler flags), and the shared library is built
only when no library of that hash is in the cache. A later construction, in any process,
loads it in milliseconds; CasADi's ``nlpsol`` takes the library in place of the symbolic NLP.

Cache: ``$ROLLOVER_GYM_CACHE_DIR``, else ``$XDG_CACHE_HOME/rollover_gym``, else
``~/.cache/rollover_gym``; the libraries lie in its ``mpc/`` folder. The compiler is
``$CC`` or ``cc``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from rollover_gym.params import ParameterError

COMPILE_FLAGS = ("-O1", "-fPIC", "-shared")   # -O2 compiles several times longer, runs alike


def cache_dir() -> Path:
    """Where the compiled MPC libraries are kept (module docstring)."""
    root = os.environ.get("ROLLOVER_GYM_CACHE_DIR")
    if not root:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        root = str(Path(xdg) / "rollover_gym")
    return Path(root) / "mpc"


def compiler() -> str:
    """The C compiler's path, or a ParameterError naming the option that needs it."""
    cc = os.environ.get("CC", "cc")
    path = shutil.which(cc)
    if path is None:
        raise ParameterError(f"mpc.compiled = True needs a C compiler: {cc!r} (from $CC, "
                             "default 'cc') is not on the PATH; install one or use "
                             "compiled=False")
    return path


def compiled_library(solver: ca.Function) -> tuple[Path, bool]:
    """The shared library of ``solver``'s NLP functions and whether it was built now
    (False: found in the cache). The build goes to a temporary file that is renamed into
    place, so processes that build the same library at once never load a partial one."""
    cc = compiler()
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        src = Path(tmp) / "nlp.c"
        # generate_dependencies takes a bare file name and writes it in the working directory
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            solver.generate_dependencies("nlp.c")
        finally:
            os.chdir(cwd)
        code = src.read_bytes()
        key = hashlib.sha256(code + repr((ca.__version__, COMPILE_FLAGS)).encode())
        lib = folder / f"nlp_{key.hexdigest()[:24]}.so"
        if lib.is_file():
            return lib, False
        out = Path(tmp) / "nlp.so"
        run = subprocess.run([cc, *COMPILE_FLAGS, str(src), "-o", str(out)],
                             capture_output=True, text=True)
        if run.returncode != 0:
            raise RuntimeError(f"compiling the MPC's NLP with {cc} failed: "
                               f"{run.stderr.strip()[-2000:]}")
        os.replace(out, lib)
    return lib, True
