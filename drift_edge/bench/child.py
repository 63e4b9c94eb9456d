"""How the bench parent starts a child process (a bench worker, a GEMM calibration, a profile
worker) and reads its one result line: a fresh interpreter that imports nothing from the working
directory, the thread environment set, a timeout, and a failure as ``{"ok": false, "error"}``."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from .worker import MARK, THREAD_ENV

#: the package's parent folder: site-packages when installed, the source tree otherwise
PKG_ROOT = str(Path(__file__).resolve().parents[2])
#: how a child starts: ``python -c`` puts the working directory first on sys.path, so it is removed
#: before anything is imported (only the built-in ``sys`` is), the package's own root goes first
#: instead, then the module runs as ``__main__``. ``python -m`` would import a ``numpy.py`` or
#: ``onnxruntime.py`` from the folder the user's shell is in.
_SAFE_MAIN = ("import sys; del sys.path[0]; root = {root!r}; "
              "root in sys.path or sys.path.insert(0, root); "
              "import runpy; runpy.run_module({module!r}, run_name='__main__', alter_sys=True)")


def child_command(module: str, *args: str) -> list[str]:
    """The command line of a drift-edge child process (bench worker, GEMM calibration) that
    imports nothing from the working directory."""
    return [sys.executable, "-c", _SAFE_MAIN.format(root=PKG_ROOT, module=module), *args]


def _child_env(threads: int) -> dict:
    env = dict(os.environ)
    for k in THREAD_ENV:
        env[k] = str(threads)
    return env


def run_child(module: str, spec: dict, threads: int, timeout: float) -> dict:
    cmd = child_command(module, "--spec", json.dumps(spec))
    try:
        cp = subprocess.run(cmd, env=_child_env(threads), capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"ok": False, "error": f"timed out after {timeout:.0f} s"}
    for line in reversed(cp.stdout.splitlines()):
        if line.startswith(MARK):
            return json.loads(line[len(MARK):])
    tail = (cp.stderr or cp.stdout or "").strip().splitlines()
    return {"ok": False, "error": f"worker exited {cp.returncode}: {tail[-1] if tail else 'no output'}"[:500]}
