"""Every file of a finished run damaged four ways: resume, report and export repair it to the
same result or refuse in one line naming the file; none gives a wrong result silently.

A run of 6 presses is made once (and a second one, another seed, for the swaps); each case
damages a copy: the file truncated to half, one byte flipped, deleted, or swapped with the other
run's. "The same" is the clean run's table, presses, maps and export, bit for bit.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from palpate.cli import main

RUN = ["run", "--config", "c02", "--budget", "3,2,1", "--snapshot-every", "3"]
# What a finished run of `palpate run` holds (a new file is noticed by the first test).
FILES = (
    ".palpate.lock",
    "maps.npz",
    "origin.json",
    "reference.npz",
    "result.json",
    "run.json",
    "snapshots.npz",
    "steps.jsonl",
    "topography.ply",
    *(f"touches/{i:05d}.npz" for i in range(6)),
    "training.npz",
    "truth.npz",
    "watch/latest.png",
    "watch/maps_00003.png",
    "watch/maps_00006.png",
)
DAMAGES = ("truncated", "flipped", "deleted", "swapped")
# The quick cases (the rest are marked slow): one of each damage on the files read most.
QUICK = {
    ("steps.jsonl", "truncated"),
    ("touches/00003.npz", "flipped"),
    ("origin.json", "swapped"),
}
# Pictures for a person, read back by nothing: a resume draws them again or leaves them be.
PICTURES = ("watch/",)


def _untimed(report: str) -> str:
    """A report without what differs between two sessions: the wall seconds and stage times."""
    lines = report.split("\nstage ")[0].splitlines()
    header = lines[0] if lines else ""
    end = header.find("wall s") + len("wall s")
    if end >= len("wall s"):  # the summary table's wall column, right-aligned under its name
        lines = [line[: end - 11] + " " * 11 + line[end:] for line in lines]
    return "\n".join(lines)


def _main(capsys, *argv: str) -> tuple[int, str, str]:
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """The clean run, the other seed's, and the clean outputs to compare with."""
    root = tmp_path_factory.mktemp("corruption")
    made = {}
    for name, seed in (("clean", "0"), ("other", "1")):
        assert main([*RUN, "--seed", seed, "--out", str(root / name)]) == 0
        made[name] = root / name
    return made


@pytest.fixture(scope="module")
def clean(runs, tmp_path_factory) -> dict[str, object]:
    """What the clean run reports, records and exports."""
    import contextlib
    import io

    report = io.StringIO()
    with contextlib.redirect_stdout(report):
        assert main(["report", str(runs["clean"]), "--no-figures"]) == 0
    export = _export(runs["clean"] / "proposed", tmp_path_factory.mktemp("clean") / "x.h5")
    record = _record(runs["clean"])
    return {"report": _untimed(report.getvalue()), "record": record, "export": export}


def _export(run_dir: Path, out: Path) -> dict[str, object] | None:
    """The exported file's every dataset and attribute (None without the [export] extra)."""
    try:
        import h5py
    except ImportError:
        return None
    if main(["export", str(run_dir), "--out", str(out)]) != 0:
        return None
    found: dict[str, object] = {}
    with h5py.File(out, "r") as file:

        def visit(name: str, item: object) -> None:
            if isinstance(item, h5py.Dataset):
                value = np.asarray(item[()])
                # Texts come back as objects: compare them, not the addresses they sit at.
                found[name] = value.tolist() if value.dtype.kind == "O" else value.tobytes()
            found[f"{name}@"] = {k: str(v) for k, v in item.attrs.items()}

        file.visititems(visit)
    return found


def _record(out: Path) -> dict[str, object]:
    """What the run recorded, less the wall times: presses, measurements, maps, result, origin."""
    run = out / "proposed"
    steps = [json.loads(line) for line in (run / "steps.jsonl").read_text().splitlines()]
    for step in steps:
        step.pop("timing")
        # A touch pressed again has other bytes only in its timing note (`meta`).
        step.pop("touch_sha256", None)
    result = json.loads((run / "result.json").read_text())
    result.pop("wall_time_s", None)
    result.pop("resumed_from", None)  # a resume of a finished run replays all its presses
    arrays = {}
    for name in ("maps", "snapshots", "training", "truth", "reference"):
        with np.load(run / f"{name}.npz") as data:
            arrays[name] = {k: data[k].tobytes() for k in data.files}
    touches = []
    for path in sorted((run / "touches").glob("*.npz")):
        with np.load(path) as data:
            touches.append({k: data[k].tobytes() for k in data.files if k != "meta"})
    return {
        "steps": steps,
        "result": result,
        "arrays": arrays,
        "touches": touches,
        "topography": (run / "topography.ply").read_bytes(),
        # A resume does not write a deleted origin again: it goes on from run.json alone.
        "origin": _json_or_none(run / "origin.json"),
        "run": json.loads((run / "run.json").read_text()),
    }


def _json_or_none(path: Path) -> object:
    return json.loads(path.read_text()) if path.is_file() else None


def _damaged(runs: dict[str, Path], target: Path, name: str, damage: str) -> bool:
    """A copy of the clean run with ``name`` damaged (False: this damage changes nothing)."""
    shutil.copytree(runs["clean"], target)
    path = target / "proposed" / name
    data = path.read_bytes()
    if damage == "deleted":
        path.unlink()
        return True
    if damage == "swapped":
        other = runs["other"] / "proposed" / name
        if not other.exists() or other.read_bytes() == data:
            return False
        shutil.copyfile(other, path)
        return True
    if not data:
        return False
    if damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    else:
        middle = len(data) // 2
        path.write_bytes(data[:middle] + bytes([data[middle] ^ 0xFF]) + data[middle + 1 :])
    return True


def _verdict(status: int, err: str, name: str, same: bool) -> str:
    """``repaired`` (the clean result), ``refused`` (one line naming the file), else a fault."""
    if status == 0:
        return "repaired" if same else "SILENT"
    one_line = err.startswith("palpate: error: ") and err.count("\n") == 1
    if not one_line:
        return "NOT ONE LINE"
    return "refused" if Path(name).name in err or name.split("/")[0] in err else "UNNAMED"


def _cases():
    for name in FILES:
        for damage in DAMAGES:
            marks = () if (name, damage) in QUICK else (pytest.mark.slow,)
            yield pytest.param(name, damage, marks=marks, id=f"{name}-{damage}")


def test_the_run_holds_the_files_the_suite_damages(runs):
    run = runs["clean"] / "proposed"
    held = sorted(str(p.relative_to(run)) for p in run.rglob("*") if p.is_file())
    assert held == sorted(FILES)


@pytest.mark.parametrize(("name", "damage"), list(_cases()))
def test_a_damaged_file_is_repaired_or_refused_never_silent(
    runs, clean, tmp_path, capsys, name, damage
):
    verdicts = {}
    # report on the damaged run as it is
    if not _damaged(runs, tmp_path / "report", name, damage):
        pytest.skip(f"{damage} leaves {name} as it is")
    status, out, err = _main(capsys, "report", str(tmp_path / "report"), "--no-figures")
    if status == 0 and out.startswith(f"{tmp_path / 'report' / 'proposed'} is unfinished: "):
        # The presses recorded so far, under a line that says the run lacks its final files
        # and to resume it (what the final files held, such as the base-rate map, shows '-').
        verdicts["report"] = "noted"
    else:
        verdicts["report"] = _verdict(status, err, name, _untimed(out) == clean["report"])
    # export of the damaged run as it is
    if clean["export"] is not None:
        _damaged(runs, tmp_path / "export", name, damage)
        exported = _export(tmp_path / "export" / "proposed", tmp_path / "x.h5")
        status = 0 if exported is not None else 2
        err = capsys.readouterr().err
        verdicts["export"] = _verdict(status, err, name, exported == clean["export"])
    # resume, then the run as it stands afterwards
    _damaged(runs, tmp_path / "resume", name, damage)
    status, _, err = _main(capsys, "run", "--out", str(tmp_path / "resume"), "--resume")
    same = False
    if status == 0:
        after = _record(tmp_path / "resume")
        status_r, out, _ = _main(capsys, "report", str(tmp_path / "resume"), "--no-figures")
        expected = dict(clean["record"])
        if (name, damage) == ("origin.json", "deleted"):
            expected["origin"] = None
        same = after == expected and status_r == 0 and _untimed(out) == clean["report"]
        if name.startswith(PICTURES):
            same = same and (tmp_path / "resume" / "proposed" / name).is_file()
    verdicts["resume"] = _verdict(status, err, name, same)
    print(json.dumps({"case": f"{name} {damage}", **verdicts}))  # the counts: pytest -rP
    faults = {k: v for k, v in verdicts.items() if v not in ("repaired", "refused", "noted")}
    assert not faults, f"{name} {damage}: {verdicts}"
