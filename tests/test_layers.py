"""The layers point down. Between packages: the ``platoon`` command (``platoon_cli``) above
``training`` above ``baselines`` above ``platoon_env``. Inside ``platoon_env``::

    viz  ->  analysis  ->  envs  ->  core  ->  task  ->  control, slam, sim  ->  maps, config  ->  util

(a layer may import any layer below it, never one above; ``control``, ``slam`` and ``sim`` are one
layer). The library never parses a command line (no ``argparse`` under ``platoon_env``), and the
physics, SLAM, control, task and core layers import no Gymnasium, PettingZoo or RL library.
Checked on the import statements of every module (AST), so an upward import anywhere — also inside
a function — fails here. On the same syntax trees: no function of the library takes more than
:data:`MAX_PARAMETERS` parameters (kernels take named bundles of arrays instead).
"""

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
#: the layers of platoon_env, top first; a sub-package may import only its own layer and those below
LAYERS = (
    ("viz",),
    ("analysis",),
    ("envs",),
    ("core",),
    ("task",),
    ("control", "slam", "sim"),
    ("maps", "config"),
    ("util",),
)
#: known exceptions: (importing sub-package, imported module prefix)
ALLOWED = {
    ("config", "platoon_env.slam.config"),  # SlamConfig is defined beside the SLAM it configures
    ("config", "platoon_env.task.scenarios"),  # EnvConfig checks the scenario name against the registry
}
#: sub-packages of platoon_env that must not import the RL API libraries
API_FREE = ("platoon_env/sim", "platoon_env/slam", "platoon_env/maps", "platoon_env/core", "platoon_env/control",
            "platoon_env/task", "platoon_env/config", "platoon_env/util")
API_LIBRARIES = {"gymnasium", "pettingzoo", "stable_baselines3", "ray", "torch"}
#: the most parameters a function under platoon_env may take (positional, keyword-only, ``*args``
#: and ``**kwargs`` each count; a method's ``self`` / ``cls`` does not)
MAX_PARAMETERS = 12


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


def _layer(sub: str) -> int | None:
    return next((i for i, names in enumerate(LAYERS) if sub in names), None)


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_upward_imports(package):
    bad = []
    for path in _modules(package):
        for line, name in _imports(path):
            top = name.split(".")[0]
            if top in FORBIDDEN[package]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_every_sub_package_of_platoon_env_has_a_layer():
    subs = sorted(p.name for p in (ROOT / "platoon_env").iterdir() if p.is_dir() and (p / "__init__.py").exists())
    assert [s for s in subs if _layer(s) is None] == []
    loose = sorted(p.name for p in (ROOT / "platoon_env").glob("*.py") if p.name != "__init__.py")
    assert loose == [], f"the package root holds only its public face (__init__.py), found {loose}"


def test_no_upward_imports_inside_platoon_env():
    bad = []
    for path in _modules("platoon_env"):
        rel = path.relative_to(ROOT / "platoon_env")
        if len(rel.parts) < 2:
            continue  # the root's public face may import anything of the package
        sub = rel.parts[0]
        mine = _layer(sub)
        for line, name in _imports(path):
            parts = name.split(".")
            if parts[0] != "platoon_env" or len(parts) < 2 or parts[1] == sub:
                continue
            theirs = _layer(parts[1])
            if theirs is not None and theirs < mine and not any(
                    s == sub and name.startswith(prefix) for s, prefix in ALLOWED):
                bad.append(f"platoon_env/{rel}:{line} ({sub}) imports {name} ({parts[1]}, a layer above)")
    assert not bad, "upward imports inside platoon_env:\n" + "\n".join(bad)


def test_the_library_never_parses_a_command_line():
    bad = [f"{path.relative_to(ROOT)}:{line}" for path in _modules("platoon_env")
           for line, name in _imports(path) if name.split(".")[0] in ("argparse", "optparse", "getopt")]
    assert not bad, "command-line parsing belongs to platoon_cli:\n" + "\n".join(bad)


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


def _parameter_counts(path: Path) -> list[tuple[int, str, int]]:
    """``(line, name, parameters)`` of every function and method defined in ``path`` (nested ones too)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            a = node.args
            positional = [arg.arg for arg in a.posonlyargs + a.args]
            n = len(positional) + len(a.kwonlyargs) + (a.vararg is not None) + (a.kwarg is not None)
            n -= bool(positional) and positional[0] in ("self", "cls")
            found.append((node.lineno, node.name, n))
    return found


def test_no_function_of_the_library_takes_more_than_twelve_parameters():
    bad = [f"{path.relative_to(ROOT)}:{line} {name} takes {n}"
           for path in _modules("platoon_env") for line, name, n in _parameter_counts(path) if n > MAX_PARAMETERS]
    assert not bad, f"functions with more than {MAX_PARAMETERS} parameters (bundle them):\n" + "\n".join(bad)


def test_the_parameter_count_sees_every_kind_of_parameter(tmp_path):
    mod = tmp_path / "m.py"
    mod.write_text("def f(a, /, b, *c, d, **e):\n    def g(self, x): pass\n"
                   "class K:\n    def m(self, y, z=1): pass\n    @classmethod\n    def c(cls): pass\n"
                   "async def h(*, k): pass\n")
    assert sorted(_parameter_counts(mod)) == [(1, "f", 5), (2, "g", 1), (4, "m", 2), (6, "c", 0), (7, "h", 1)]
