"""Run Python code in a child process with numba's bounds checking on (``NUMBA_BOUNDSCHECK=1``).

An out-of-bounds index in a compiled kernel then raises ``IndexError`` instead of reading or
writing past an array. numba's on-disk cache does not tell builds with and without bounds
checking apart, so the child compiles into a cache folder of its own, kept between runs under the
system's temporary folder and named after the sources (a cache index written by other sources can
name types that no longer exist, which numba cannot load).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _sources_key() -> str:
    digest = hashlib.sha1()
    for path in sorted((ROOT / "platoon_env").rglob("*.py")):
        digest.update(f"{path.relative_to(ROOT)}:{path.stat().st_size}:{path.stat().st_mtime_ns}".encode())
    return digest.hexdigest()[:12]


CACHE_DIR = Path(tempfile.gettempdir()) / f"platoon_env-numba-boundscheck-{os.getuid()}-{_sources_key()}"


def run_checked(code: str, timeout: float = 600.0) -> subprocess.CompletedProcess:
    """Run ``code`` with ``python -c`` under bounds checking; returns the finished process (stdout
    and stderr captured as text)."""
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(CACHE_DIR))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, env=env,
                          cwd=ROOT)
