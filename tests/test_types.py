"""The package's types: mypy is clean on it, and type checkers can find it where it is installed.

`python -m mypy` (configured in pyproject.toml's ``[tool.mypy]``) checks the installed package;
under the README's editable install that is setup.cfg's strict-mode link tree, whose paths this
test maps back to the source files when it lists the errors.
"""

import importlib.util
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
# The top-level import names: palpate itself and each folder that package-dir maps into it.
TOP_PACKAGES = ["palpate", *PYPROJECT["tool"]["setuptools"]["package-dir"]]
_LOCATION = re.compile(r"^(?P<path>[^:\n]+\.py)(?=:\d+:)", flags=re.M)


def test_mypy_checks_every_top_level_package():
    assert sorted(PYPROJECT["tool"]["mypy"]["packages"]) == sorted(TOP_PACKAGES)


@pytest.mark.parametrize("name", TOP_PACKAGES)
def test_a_type_checker_finds_the_package_on_a_plain_path(name):
    """mypy and pyright read sys.path's folders and .pth paths; they run no import hook."""
    spec = importlib.util.find_spec(name)
    assert spec is not None and spec.origin is not None
    relative = Path(*name.split("."), "__init__.py")
    holders = [entry for entry in sys.path if entry and (Path(entry) / relative).is_file()]
    assert holders, (
        f"{name} is imported from {spec.origin} but no sys.path folder holds {relative}: the "
        "install hides it from type checkers (is setup.cfg's editable mode still strict?)"
    )


def _source_path(match: re.Match[str]) -> str:
    """A link-tree path in mypy's output, as the source file it links to."""
    path = (ROOT / match["path"]).resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def test_mypy_is_clean_on_the_package():
    pytest.importorskip("mypy", reason="mypy comes with the test extra")
    done = subprocess.run(
        [sys.executable, "-m", "mypy"], cwd=ROOT, capture_output=True, text=True, check=False
    )
    report = _LOCATION.sub(_source_path, done.stdout + done.stderr)
    assert done.returncode == 0, report
