"""The README's two commands exist, and CI runs exactly the README's test command."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands() -> dict[str, str]:
    text = (ROOT / "README.md").read_text()
    found = re.findall(r"^(Main job|Tests):\n\n```sh\n(.+?)\n```", text, flags=re.M)
    return dict(found)


def test_readme_gives_main_job_and_test_commands():
    commands = _readme_commands()
    assert set(commands) == {"Main job", "Tests"}


def test_ci_runs_the_readme_test_command():
    ci_lines = [
        line
        for line in (ROOT / ".ci" / "run").read_text().splitlines()
        if line.strip() and not line.startswith(("#", "set ", "cd "))
    ]
    assert ci_lines == [_readme_commands()["Tests"]]
