"""MkDocs hook: the API reference pages, one per package, generated at build time.

Every public module (no part of its name starting with ``_``) of the packages in :data:`PACKAGES`
is found in the source tree and rendered by mkdocstrings from its docstrings; a package's own page
holds its docstring, then each of its modules. A module added or moved in the code appears on the
right page without editing the docs. The pages join the nav under the entry named :data:`SECTION`.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File

SECTION = "API reference"
#: (package, its sub-packages that get a page of their own), in the order of the nav
PACKAGES = (
    ("platoon_env", ("envs", "config", "core", "task", "control", "slam", "sim", "maps", "analysis", "viz", "util")),
    ("baselines", ()),
    ("training", ()),
    ("platoon_cli", ()),
)


def _public(path: Path, root: Path) -> bool:
    parts = path.relative_to(root).with_suffix("").parts
    return not any(p.startswith("_") and p != "__init__" for p in parts)


def _modules(package_dir: Path, root: Path, recursive: bool) -> list[str]:
    files = sorted(package_dir.rglob("*.py") if recursive else package_dir.glob("*.py"))
    names = []
    for f in files:
        if not _public(f, root) or (f.name == "__init__.py" and f.parent == package_dir):
            continue
        parts = f.relative_to(root).with_suffix("").parts
        names.append(".".join(parts[:-1] if f.name == "__init__.py" else parts))  # a nested package: its own
    return names


def pages(root: Path) -> dict[str, tuple[str, str]]:
    """``{page path: (title, markdown)}`` of the reference."""
    out: dict[str, tuple[str, str]] = {}
    for package, subpackages in PACKAGES:
        pkg_dir = root / package
        if not (pkg_dir / "__init__.py").is_file():
            raise PluginError(f"docs/hooks/api.py: no package {package} in {root}")
        groups = [(package, pkg_dir, False)] + [(f"{package}.{s}", pkg_dir / s, True) for s in subpackages]
        for name, folder, recursive in groups:
            if not (folder / "__init__.py").is_file():
                raise PluginError(f"docs/hooks/api.py: no package {name} (a renamed sub-package? edit PACKAGES)")
            body = [f"# `{name}`", "", f"::: {name}", "    options:", "      members: false",
                    "      show_root_heading: false", ""]
            for module in _modules(folder, root, recursive):
                body += [f"::: {module}", ""]
            out[f"api/{name}.md"] = (name, "\n".join(body))
    return out


def _root(config) -> Path:
    return Path(config.config_file_path).resolve().parent


def on_config(config, **kwargs):
    entries = [{title: path} for path, (title, _body) in pages(_root(config)).items()]
    for item in config.nav or []:
        if isinstance(item, dict) and SECTION in item:
            section = item[SECTION]
            item[SECTION] = (section if isinstance(section, list) else [section]) + entries
            return config
    raise PluginError(f"mkdocs.yml: the nav has no entry {SECTION!r} for the generated API pages")


def on_files(files, config, **kwargs):
    for path, (_title, body) in pages(_root(config)).items():
        files.append(File.generated(config, path, content=body))
    return files
