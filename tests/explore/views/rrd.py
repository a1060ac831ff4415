"""Reading .rrd files back with Rerun's own CLI (the live view's tests, here and in tests/cli)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest


def rerun_cli() -> str:
    """The `rerun` CLI beside this Python, or skip the test (the [viz] extra is missing)."""
    found = Path(sys.executable).with_name("rerun")
    if not found.is_file() or not has_rerun():
        pytest.skip("the live view needs the [viz] extra (rerun-sdk), not installed here")
    return str(found)


def has_rerun() -> bool:
    try:
        import rerun  # noqa: F401
    except ImportError:
        return False
    return True


def rrd_entities(path):
    """The entity paths an .rrd file holds, read back by Rerun's own reader."""
    done = subprocess.run(
        [rerun_cli(), "rrd", "print", str(path)], capture_output=True, text=True, check=True
    )
    return {
        line.split(" - ")[1].strip()
        for line in done.stdout.splitlines()
        if line.startswith("Chunk(") and " - " in line
    }


def verify_rrd(path):
    done = subprocess.run([rerun_cli(), "rrd", "verify", str(path)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done


def rrd_view_origins(path):
    """The space origins of the views an .rrd file's blueprint lays out."""
    done = subprocess.run(
        [rerun_cli(), "rrd", "print", "-vvv", str(path)], capture_output=True, text=True, check=True
    )
    kinds = ("[2D]", "[3D]", "[TimeSeries]", "[TextLog]")
    return {
        origin
        for line in done.stdout.splitlines()
        if any(kind in line for kind in kinds)
        for origin in re.findall(r"\[(/[\w/.-]*)\]", line)
    }
