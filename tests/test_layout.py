"""The dependency rule (docs/ARCHITECTURE.md, "Layout"), checked on the source and the install.

No module-level import cycle anywhere; the contract imports nothing of the project; hardware
imports only the contract; sim and hardware never import each other; the method imports
neither; the rooms of explore/ and hardware/ keep their order (by prefix); the installed
distribution exposes the one top-level name ``palpate``.
"""

import ast
import graphlib
import importlib
import importlib.metadata
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Import name of each top-level folder (pyproject.toml's package-dir).
FOLDERS = {
    "palpate": "palpate",
    "explore": "palpate.explore",
    "sim": "palpate.sim",
    "hardware": "palpate.hardware",
    "assets": "palpate.assets",
}
CONTRACT = {"palpate.explore.rig", "palpate.explore.errors"}
DATA = "palpate.assets"
# The rooms of explore/, in layer order (ARCHITECTURE.md, "Layout"): the root holds the contract
# (rig, errors, seeding) and the loop (episode, playback) between runs and sweeps.
METHOD, RUNS, SWEEPS, VIEWS, OFFLINE = (
    f"palpate.explore.{room}" for room in ("method", "runs", "sweeps", "views", "offline")
)
LOOP = ("palpate.explore.episode", "palpate.explore.playback")
ROOT_LEVEL = {*CONTRACT, "palpate.explore.seeding", "palpate.explore", "palpate"}
# hardware/: the host's driver, the emulated board, and the GRBL knowledge both ends share.
DRIVER, EMULATOR = "palpate.hardware.grbl", "palpate.hardware.emulator"
GRBL_SHARED = {"palpate.hardware.codes", "palpate.hardware.gcode", "palpate.hardware.motion"}


def _modules() -> dict[str, Path]:
    found = {}
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join([package, *parts])] = path
    return found


MODULES = _modules()


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _import_nodes(tree: ast.Module, module_level: bool) -> list[ast.Import | ast.ImportFrom]:
    """Import statements: all of them, or those run at import time (no functions, no
    ``if TYPE_CHECKING:``)."""
    if not module_level:
        return [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]
    found, todo = [], list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.Import | ast.ImportFrom):
            found.append(node)
        elif isinstance(node, ast.If) and not _is_type_checking(node):
            todo += node.body + node.orelse
        elif isinstance(node, ast.Try):
            todo += node.body + node.orelse + node.finalbody
            todo += [s for handler in node.handlers for s in handler.body]
    return found


def _resolve(module: str, path: Path, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".")
    base = base if path.name == "__init__.py" else base[:-1]
    base = base[: len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(module: str, module_level: bool = False) -> set[str]:
    """The project modules ``module`` imports (``from a import b`` counts ``a.b`` if a module)."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in _import_nodes(tree, module_level):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
            continue
        source = _resolve(module, path, node)
        names.add(source)
        names |= {f"{source}.{alias.name}" for alias in node.names}
    return {name for name in names if name in MODULES and name != module}


def _offenders(prefix: str, allowed) -> list[str]:
    return [
        f"{module} imports {sorted(bad)}"
        for module in MODULES
        if module == prefix or module.startswith(prefix + ".")
        if (bad := {name for name in _imports(module) if not allowed(name)})
    ]


def _inside(name: str, *prefixes: str) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def test_no_module_level_import_cycle():
    graph = {module: _imports(module, module_level=True) for module in MODULES}
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as error:
        pytest.fail(f"import cycle: {' -> '.join(error.args[1])}")


def test_the_layout_test_sees_the_project():
    assert {
        "palpate.explore.episode",
        "palpate.sim.env",
        "palpate.hardware.grbl.controller",
    } <= set(MODULES)
    assert "palpate.explore.rig" in _imports("palpate.explore.episode")


def test_the_contract_imports_nothing_of_the_project():
    for module in sorted(CONTRACT):
        assert _imports(module) <= CONTRACT, module


def test_hardware_imports_only_the_contract():
    allowed = CONTRACT | {"palpate.explore"}  # the package itself re-exports the contract
    assert not _offenders(
        "palpate.hardware", lambda n: n in allowed or _inside(n, "palpate.hardware", DATA)
    )


def test_sim_never_imports_hardware_nor_the_cli():
    assert not _offenders(
        "palpate.sim", lambda n: not _inside(n, "palpate.hardware", "palpate.cli")
    )


def test_the_method_imports_neither_sim_nor_hardware():
    forbidden = ("palpate.sim", "palpate.hardware", "palpate.cli")
    assert not _offenders("palpate.explore", lambda n: not _inside(n, *forbidden))


def _imported_names(module: str, prefix: str) -> list[tuple[str, str]]:
    """(source, name) of every ``from SOURCE import NAME`` in ``module`` with SOURCE in
    ``prefix``; a plain ``import SOURCE`` counts as importing the module itself."""
    path = MODULES[module]
    found = []
    for node in _import_nodes(ast.parse(path.read_text()), module_level=False):
        if isinstance(node, ast.Import):
            found += [(a.name, a.name) for a in node.names if _inside(a.name, prefix)]
        elif _inside(source := _resolve(module, path, node), prefix):
            found += [(source, alias.name) for alias in node.names]
    return found


def _not_types(room: str, prefix: str) -> list[str]:
    """What modules of ``room`` import from ``prefix`` that is not a class."""
    return [
        f"{module} imports {name} from {source}"
        for module in MODULES
        if _inside(module, room)
        for source, name in _imported_names(module, prefix)
        if not isinstance(getattr(importlib.import_module(source), name, None), type)
    ]


def test_the_method_imports_nothing_of_runs_sweeps_views_offline_or_the_loop():
    assert not _offenders(METHOD, lambda n: n in ROOT_LEVEL or _inside(n, METHOD, DATA))


def test_runs_take_the_methods_types_only():
    assert not _offenders(RUNS, lambda n: n in ROOT_LEVEL or _inside(n, RUNS, METHOD))
    assert not _not_types(RUNS, METHOD)


def test_the_loop_imports_nothing_of_sweeps_views_or_offline_tools():
    for module in LOOP:
        assert not _offenders(module, lambda n: not _inside(n, SWEEPS, VIEWS, OFFLINE))


def test_sweeps_import_no_view_no_offline_tool_and_no_cli():
    forbidden = (VIEWS, OFFLINE, "palpate.cli")
    assert not _offenders(SWEEPS, lambda n: not _inside(n, *forbidden))


def test_views_import_no_cli_and_take_the_sweeps_and_the_loops_types_only():
    assert not _offenders(VIEWS, lambda n: not _inside(n, OFFLINE, "palpate.cli"))
    assert not _not_types(VIEWS, SWEEPS)
    assert not [bad for loop in LOOP for bad in _not_types(VIEWS, loop)]


def test_offline_tools_import_no_view_and_the_sweeps_types_only():
    assert not _offenders(OFFLINE, lambda n: not _inside(n, VIEWS, "palpate.cli"))
    assert not _not_types(OFFLINE, SWEEPS)


def test_the_emulator_imports_nothing_of_the_driver_but_the_shared_grbl_codes():
    assert not _offenders(EMULATOR, lambda n: n in GRBL_SHARED or _inside(n, EMULATOR))


def test_the_driver_imports_nothing_of_the_emulator():
    assert not _offenders(DRIVER, lambda n: not _inside(n, EMULATOR))


def test_the_room_rules_see_every_room():
    rooms = {METHOD, RUNS, SWEEPS, VIEWS, OFFLINE, DRIVER, EMULATOR}
    assert rooms <= set(MODULES)
    assert all(any(_inside(m, room) and m != room for m in MODULES) for room in rooms)
    # the type check can fail: a function imported from the method is not a type
    assert "palpate.explore.method.perception" in dict(
        _imported_names("palpate.explore.offline.raster", METHOD)
    )
    assert _not_types(OFFLINE, METHOD)


def test_every_package_is_in_the_distribution():
    """A wheel holds only the packages pyproject.toml lists: a new room must be listed."""
    listed = set(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    packages = {m for m, path in MODULES.items() if path.name == "__init__.py"}
    assert packages == listed


def test_every_module_has_a_test_file_or_a_line_saying_where_it_is_tested():
    """tests/ mirrors the packages: ``explore/method/gp.py`` -> ``tests/explore/method/test_gp.py``,
    or a test module's docstring names it in a paragraph starting "Also tests"."""
    mirrors = {"palpate.explore": "explore", "palpate.hardware": "hardware", "palpate.sim": "sim"}
    mirrors["palpate.cli"] = "cli"
    named = set()
    for test in (ROOT / "tests").rglob("test_*.py"):
        doc = ast.get_docstring(ast.parse(test.read_text())) or ""
        for paragraph in doc.split("\n\n"):
            if paragraph.startswith("Also tests"):
                named |= set(re.findall(r"`([\w.]+)`", paragraph))
    missing = []
    for module, path in MODULES.items():
        top = next((p for p in mirrors if module.startswith(p + ".")), None)
        if top is None or path.name == "__init__.py":
            continue
        *folders, name = module.removeprefix(top + ".").split(".")
        test = ROOT.joinpath("tests", mirrors[top], *folders, f"test_{name}.py")
        if not test.is_file() and module.removeprefix("palpate.") not in named:
            missing.append(module)
    assert not missing, f"no test file and no 'Also tests' line: {missing}"
    assert {f"palpate.{name}" for name in named} <= set(MODULES), "an 'Also tests' names no module"


def test_the_installed_distribution_exposes_only_palpate(tmp_path):
    top_level = importlib.metadata.distribution("palpate").read_text("top_level.txt")
    assert top_level.split() == ["palpate"]
    probe = (
        "import importlib.util, sys\n"
        "names = ['explore', 'sim', 'hardware', 'palpate_assets', 'assets']\n"
        "print([n for n in names if importlib.util.find_spec(n) is not None])\n"
        "import palpate.sim.plate, palpate.hardware.calibration\n"
        "print(sorted({'mujoco', 'gymnasium'} & set(sys.modules)))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    assert done.stdout.split("\n")[:2] == ["[]", "[]"], done.stdout + done.stderr


def test_python_dash_m_palpate_prints_the_version(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "palpate", "--version"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0 and done.stdout.startswith("palpate ")


def _reexports(path: Path) -> list[str]:
    """Names in a module's ``__all__`` that it imports from elsewhere rather than defines."""
    tree = ast.parse(path.read_text())
    imported = {
        alias.asname or alias.name
        for node in tree.body
        if isinstance(node, ast.ImportFrom)
        for alias in node.names
    }
    exported = [
        element.value
        for node in tree.body
        if isinstance(node, ast.Assign)
        and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets)
        for element in node.value.elts
    ]
    return [name for name in exported if name in imported]


# Modules that still hand on names they import (to be removed as the sweep runner's were).
# Packages' __init__ modules are the public faces and may gather names.
_KNOWN_REEXPORTS = {
    "palpate.explore.views.figures",
    "palpate.explore.runs.journal",
    "palpate.sim.sensor",
    "palpate.sim.plate",
    "palpate.hardware.emulator.board",
    "palpate.hardware.grbl.controller",
}


def test_no_module_re_exports_what_it_imports():
    """Callers import a name from the module that defines it (the sweep runner re-exported 15)."""
    found = {
        module
        for module, path in MODULES.items()
        if path.name != "__init__.py" and _reexports(path)
    }
    assert "palpate.explore.sweeps.experiment" not in found
    assert found <= _KNOWN_REEXPORTS, (
        f"re-exports imported names: {sorted(found - _KNOWN_REEXPORTS)}"
    )
    # the check can fail: the contract's package gathers names from its modules
    assert "Touch" in _reexports(MODULES["palpate.explore"])
