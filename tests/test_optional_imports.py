"""The optional extras stay optional: Rerun only in explore/views/live.py, h5py and pyarrow only in
explore/runs/export.py, pygame only in sim/window.py, each imported inside a function, so the
method core never loads them; the learn extra's torch and stable-baselines3 only in
benchmarks/learn.py."""

import ast
import subprocess
import sys

from tests.test_layout import MODULES, _import_nodes

OPTIONAL = {
    "rerun": "palpate.explore.views.live",
    "h5py": "palpate.explore.runs.export",
    "pyarrow": "palpate.explore.runs.export",
    "pygame": "palpate.sim.window",
}


def _imported(module: str, module_level: bool) -> set[str]:
    tree = ast.parse(MODULES[module].read_text())
    names = set()
    for node in _import_nodes(tree, module_level):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif node.module and not node.level:
            names.add(node.module.split(".")[0])
    return names


def test_optional_libraries_are_imported_only_where_they_belong_and_lazily():
    for module in MODULES:
        anywhere = _imported(module, module_level=False)
        at_import = _imported(module, module_level=True)
        for library, home in OPTIONAL.items():
            assert library not in at_import, f"{module} imports {library} at import time"
            if library in anywhere:
                assert module == home, f"{module} imports {library}; only {home} may"


def test_running_an_episode_loads_no_optional_library():
    probe = (
        "import sys\n"
        "import palpate.cli, palpate.explore.episode\n"
        "import palpate.explore.views.live, palpate.explore.runs.export, palpate.sim.env\n"
        "print(sorted({'rerun', 'h5py', 'pyarrow', 'pygame'} & set(sys.modules)))\n"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]", done.stdout + done.stderr


def test_no_module_of_the_package_imports_the_learn_extra():
    for module in MODULES:
        names = _imported(module, module_level=False)
        assert not names & {"torch", "stable_baselines3"}, f"{module} imports the learn extra"
