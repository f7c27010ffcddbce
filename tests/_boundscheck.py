"""Run Python code in a child process with numba's bounds checking on (``NUMBA_BOUNDSCHECK=1``).

An out-of-bounds index in a compiled kernel then raises ``IndexError`` instead of reading or
writing past an array. numba's on-disk cache does not tell builds with and without bounds
checking apart, so the child compiles into a cache folder of its own (kept between runs, under
the system's temporary folder).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CACHE_DIR = Path(tempfile.gettempdir()) / f"platoon_env-numba-boundscheck-{os.getuid()}"


def run_checked(code: str, timeout: float = 600.0) -> subprocess.CompletedProcess:
    """Run ``code`` with ``python -c`` under bounds checking; returns the finished process (stdout
    and stderr captured as text)."""
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(CACHE_DIR))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, env=env,
                          cwd=ROOT)
