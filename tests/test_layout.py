"""The one dependency rule (DESIGN section 1), checked on the source: explore imports neither sim
nor hardware (except the composition root, inside functions); sim and hardware never import
each other."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"explore": {"sim", "hardware"}, "sim": {"hardware"}, "hardware": {"sim"}}
COMPOSITION_ROOTS = {ROOT / "explore" / "cli.py"}


def _imports(tree: ast.AST, top_level_only: bool) -> set[str]:
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    found = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_packages_respect_the_dependency_rule(package):
    offenders = []
    for path in sorted((ROOT / package).rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        # The composition root may import everything, but only inside its subcommands.
        imported = _imports(tree, top_level_only=False)
        if path in COMPOSITION_ROOTS:
            imported = _imports(tree, top_level_only=True)
        bad = imported & FORBIDDEN[package]
        if bad:
            offenders.append(f"{path.relative_to(ROOT)} imports {sorted(bad)}")
    assert not offenders, "\n".join(offenders)
