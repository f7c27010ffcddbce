"""The package layers point down: the ``platoon`` command (``platoon_cli``) above ``training`` above
``baselines`` above ``platoon_env``; inside ``platoon_env``, the physics and SLAM layers import no
Gymnasium or PettingZoo. Checked on the import statements of every module (AST), so an upward
import anywhere — also inside a function — fails here."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: package -> the project packages it must not import
FORBIDDEN = {
    "platoon_env": {"baselines", "training", "platoon_cli"},
    "baselines": {"training", "platoon_cli"},
    "training": {"platoon_cli"},
}
#: sub-packages of platoon_env that must not import the RL API libraries
API_FREE = ("platoon_env/sim", "platoon_env/slam", "platoon_env/maps", "platoon_env/core", "platoon_env/control")
API_LIBRARIES = {"gymnasium", "pettingzoo", "stable_baselines3", "ray", "torch"}


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
    return found


def _modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_upward_imports(package):
    bad = []
    for path in _modules(package):
        for line, name in _imports(path):
            top = name.split(".")[0]
            if top in FORBIDDEN[package]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_physics_and_slam_layers_import_no_rl_api():
    bad = []
    for sub in API_FREE:
        for path in sorted((ROOT / sub).rglob("*.py")):
            for line, name in _imports(path):
                if name.split(".")[0] in API_LIBRARIES:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    assert not bad, "RL API imports below the env layer:\n" + "\n".join(bad)


def test_the_check_sees_an_upward_import(tmp_path):
    """The walker finds imports inside functions too (a check that passes vacuously is no check)."""
    mod = tmp_path / "m.py"
    mod.write_text("def f():\n    from training.train import train\n    import baselines.simple\n")
    assert [name for _, name in _imports(mod)] == ["training.train", "baselines.simple"]
