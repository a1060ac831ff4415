"""Bytes per press and per run, and read time, of the run-directory formats; the depth encodings.

Runs the main job's episode (c01, proposed, 8 + 16 + 128) once in the current format, rewrites its
touches in the first format (float32 arrays), and times reading both; then compares candidate
encodings of one bead press's depth image (float16, uint16 in 0.01 mm, the stored one, lzma) on the
testbed's unquantized depth, on a sensor that quantizes to 0.01 mm, and on the synthetic rig camera.
Writes benchmarks/results/storage.json and prints a table. Times are wall clock and process CPU
(every thread's), beside the load average; ``--cpus 1`` pins the process to one CPU.

    .venv/bin/python benchmarks/storage.py [--budget 8,16,128] [--out FILE] [--cpus N]
    .venv/bin/python benchmarks/storage.py --packings RUN_DIR [--cpus N]
"""

from __future__ import annotations

import argparse
import bz2
import importlib
import io
import json
import lzma
import os
import platform
import shutil
import tempfile
import time
import zipfile
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np

from palpate.assets import asset_path
from palpate.explore.episode import run_episode
from palpate.explore.errors import ConfigurationError
from palpate.explore.method.perception import perceive
from palpate.explore.method.policies import ProposedPolicy
from palpate.explore.method.settings import Budget
from palpate.explore.runs import journal
from palpate.explore.runs.files import npz_bytes
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.runs.touchcodec import PLANES_KEY, decode_depth, encode_depth
from palpate.sim import BeadConfiguration, SimRig
from palpate.sim.params import SensorParams

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "storage.json"
BEAD_PRESS = (150.3, 45.1)  # over a cluster of c01: the largest point cloud


@contextmanager
def _first_packing() -> Iterator[None]:
    """Touch files written in the first packing (the planes as one array, one bzip2 member).

    What every version 2 run holds (a format 3 directory packs each plane on its own).
    """
    with mock.patch.object(journal, "encode_depth", lambda d, r, packed=False: encode_depth(d, r)):
        yield


class _Clock:
    """Wall and process CPU seconds (all threads) since it started."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def lap(self) -> tuple[float, float]:
        return time.perf_counter() - self.wall, time.process_time() - self.cpu


def _load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def _dir_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def _read_all(path: Path) -> tuple[float, float, int]:
    """Wall and CPU seconds to read every touch (images included) of a run, and their count."""
    clock = _Clock()
    run = RunDirectory.open(path)
    count = run.touch_count()
    for index in range(count):
        run.read_touch(index).to_touch()
    return *clock.lap(), count


def _rewrite_first_format(new: Path, old: Path) -> None:
    """Copy a run directory, its touches written as the first format wrote them."""
    shutil.copytree(new, old)
    config = json.loads((old / "run.json").read_text())
    config["version"] = 1
    (old / "run.json").write_text(json.dumps(config, indent=2) + "\n")
    source, target = RunDirectory.open(new), RunDirectory.open(old)
    for index in range(source.touch_count()):
        touch = source.read_touch(index).to_touch()
        target.write_touch(index, touch, perceive(touch), save_images=True)
    for name in ("reference", "snapshots"):  # format 1 kept these as plain float32 too
        target.write_arrays(name, source.read_arrays(name))


def _rewrite_touches(new: Path, copy: Path, version: int) -> None:
    """Copy a run directory as format ``version``, its touches written again in that format."""
    shutil.copytree(new, copy)
    config = json.loads((copy / "run.json").read_text())
    config["version"] = version  # the format a writer keeps to, as a resumed run does
    (copy / "run.json").write_text(json.dumps(config, indent=2) + "\n")
    source, target = RunDirectory.open(new), RunDirectory.open(copy)
    for index in range(source.touch_count()):
        touch = source.read_touch(index).to_touch()
        target.write_touch(index, touch, perceive(touch), save_images=True)


def runs(budget: Budget, scratch: Path) -> dict[str, dict[str, float]]:
    rig = SimRig(BeadConfiguration.read(asset_path("configurations", "c01.txt")), seed=0)
    started = time.perf_counter()
    run_episode(rig, ProposedPolicy(), seed=0, budget=budget, run_dir=scratch / "current")
    wall_s = time.perf_counter() - started
    rig.close()
    _rewrite_first_format(scratch / "current", scratch / "format-1")
    with _first_packing():
        _rewrite_touches(scratch / "current", scratch / "first-packing", version=2)
    out = {}
    for name in ("format-1", "first-packing", "current"):
        path = scratch / name
        touches = sum(p.stat().st_size for p in (path / "touches").iterdir())
        read_s, read_cpu_s, count = _read_all(path)
        out[name] = {
            "presses": count,
            "run_bytes": _dir_bytes(path),
            "touch_bytes_per_press": touches / count,
            "read_s_per_press": read_s / count,
            "read_cpu_s_per_press": read_cpu_s / count,
            "files_bytes": {
                f.name: f.stat().st_size for f in sorted(path.iterdir()) if f.is_file()
            },
        }
    for name, row in _write_times(scratch / "current", scratch / "writes").items():
        out[name]["write_s_per_press"] = row["write_s"]
        out[name]["write_cpu_s_per_press"] = row["write_cpu_s"]
        out[name]["write_cpu_s_per_press_min"] = row["write_cpu_s_min"]
    out["current"]["episode_wall_s"] = wall_s
    out["current"]["rrd_bytes"] = _rrd_bytes(scratch / "current", scratch / "view.rrd")
    return out


_FORMATS = ("format-1", "first-packing", "current")


def _write_times(
    source_dir: Path, scratch: Path, presses: int = 20, rounds: int = 1
) -> dict[str, dict[str, float]]:
    """Wall and CPU seconds to write (encode, compress, sync) one touch with its images.

    The formats take turns press by press (a shared machine's load moves), ``rounds`` times
    over the ``presses``; each press is timed alone, so the least CPU time is also given (the
    press that other processes disturbed least).
    """
    source = RunDirectory.open(source_dir)
    touches = [source.read_touch(i).to_touch() for i in range(presses)]
    perceptions = [perceive(touch) for touch in touches]
    runs: dict[str, RunDirectory] = {}
    for name in _FORMATS:
        runs[name] = RunDirectory.create(scratch / name, {"seed": 0})
        runs[name].config["version"] = {"format-1": 1, "first-packing": 2}.get(
            name, journal.RUN_FORMAT_VERSION
        )
        with _first_packing() if name == "first-packing" else _nothing():
            runs[name].write_touch(0, touches[0], perceptions[0], save_images=True)  # reference
    laps: dict[str, list[tuple[float, float]]] = {name: [] for name in _FORMATS}
    for _ in range(rounds):
        for index in range(1, presses):
            for name, run in runs.items():
                with _first_packing() if name == "first-packing" else _nothing():
                    clock = _Clock()
                    run.write_touch(index, touches[index], perceptions[index], save_images=True)
                    laps[name].append(clock.lap())
    out = {}
    for name, times in laps.items():
        wall, cpu = np.array(times).T
        out[name] = {
            "write_s": float(wall.mean()),
            "write_cpu_s": float(cpu.mean()),
            "write_cpu_s_min": float(cpu.min()),
            "write_cpu_s_median": float(np.median(cpu)),
            "write_s_min": float(wall.min()),
        }
    return out


@contextmanager
def _nothing() -> Iterator[None]:
    yield


def _rrd_bytes(run_dir: Path, rrd: Path) -> int | None:
    """Bytes of the run replayed into an .rrd file (the live view); None without Rerun."""
    from palpate.explore.playback import replay_run
    from palpate.explore.views.live import Viewer

    try:
        viewer = Viewer(str(rrd))
    except ConfigurationError:
        return None
    replay_run(run_dir, [viewer.episode("proposed")])
    viewer.close()
    return rrd.stat().st_size


def _npz_bytes(**arrays: np.ndarray) -> int:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return len(buffer.getvalue())


def encodings(depth: np.ndarray, reference: np.ndarray) -> dict[str, dict[str, object]]:
    """Candidate encodings of one depth image: bytes, whether exact, encode and decode time."""
    out: dict[str, dict[str, object]] = {}
    out["float32 (format 1)"] = {"bytes": _npz_bytes(depth=depth), "exact": True}
    half = (depth - reference).astype(np.float16)
    out["float16 against the reference"] = {
        "bytes": _npz_bytes(d=half),
        "exact": bool(np.array_equal(reference + half.astype(np.float32), depth)),
    }
    steps = np.rint((depth - reference) / np.float32(0.01))
    out["uint16 0.01 mm against the reference"] = {
        "bytes": _npz_bytes(d=steps.astype(np.int16)),
        "exact": bool(
            np.array_equal(reference + steps.astype(np.float32) * np.float32(0.01), depth)
        ),
    }
    start = time.perf_counter()
    encoded = encode_depth(depth, reference)
    encode_s = time.perf_counter() - start
    start = time.perf_counter()
    decoded = decode_depth(encoded, reference)
    decode_s = time.perf_counter() - start
    kind = json.loads(str(encoded["depth_codec"]))["kind"]
    out[f"first packing: {kind} field, second differences, bzip2 member"] = {
        "bytes": len(npz_bytes(encoded, zipfile.ZIP_BZIP2)),
        "exact": bool(np.array_equal(decoded.view(np.uint32), depth.view(np.uint32))),
        "encode_s": encode_s,
        "decode_s": decode_s,
    }
    clock = _Clock()
    stored = encode_depth(depth, reference, packed=True)
    packed_s = clock.lap()[0]
    stored_kind = json.loads(str(stored["depth_codec"]))["kind"]
    back = decode_depth(stored, reference)
    out[f"stored: {stored_kind} field, bzip2 per plane"] = {
        "bytes": len(npz_bytes(stored, zipfile.ZIP_BZIP2, stored=(PLANES_KEY,))),
        "exact": bool(np.array_equal(back.view(np.uint32), depth.view(np.uint32))),
        "encode_s": packed_s,
    }
    planes = encoded["depth_code"].tobytes()
    start = time.perf_counter()
    packed = lzma.compress(planes, preset=6)
    lzma_s = time.perf_counter() - start
    out["same field, lzma -6 instead of deflate"] = {
        "bytes": len(packed),
        "exact": True,
        "encode_s": encode_s + lzma_s,
    }
    out["same field, deflate -6 (numpy's savez_compressed)"] = {
        "bytes": _npz_bytes(**encoded),
        "exact": True,
    }
    out["same field, deflate -9"] = {"bytes": len(zlib.compress(planes, 9)), "exact": True}
    return out


def _optional(name: str) -> Any:
    try:
        return importlib.import_module(name)
    except ImportError:
        return None


def _packers() -> dict[str, tuple[Callable[[np.ndarray], list[bytes]], Callable[..., Any]]]:
    """Ways to pack one touch's encoded depth planes ``(width, n)`` uint8: pack, unpack one blob.

    Today's is bzip2 over the planes in one block (the touch file's zip member); the others are
    what a touch file could hold instead: the planes one by one, zstd, Blosc2, stdlib codecs.
    """
    out: dict[str, tuple[Callable[[np.ndarray], list[bytes]], Callable[..., Any]]] = {
        "bzip2, planes in one block (today)": (
            lambda p: [bz2.compress(p.tobytes(), 9)],
            bz2.decompress,
        ),
        "bzip2, each plane its own block": (
            lambda p: [bz2.compress(plane.tobytes(), 9) for plane in p],
            bz2.decompress,
        ),
        "deflate -1": (lambda p: [zlib.compress(p.tobytes(), 1)], zlib.decompress),
        "deflate -6": (lambda p: [zlib.compress(p.tobytes(), 6)], zlib.decompress),
        "lzma -1": (lambda p: [lzma.compress(p.tobytes(), preset=1)], lzma.decompress),
    }
    zstandard = _optional("zstandard")
    if zstandard is not None:
        for level in (3, 9):
            packer = zstandard.ZstdCompressor(level=level)
            out[f"zstd -{level}, each plane"] = (
                lambda p, c=packer: [c.compress(plane.tobytes()) for plane in p],
                zstandard.ZstdDecompressor().decompress,
            )
    blosc2 = _optional("blosc2")
    if blosc2 is not None:
        for codec, level in (
            (blosc2.Codec.ZSTD, 5),
            (blosc2.Codec.LZ4HC, 5),
            (blosc2.Codec.ZSTD, 9),
        ):
            out[f"Blosc2 {codec.name.lower()} -{level}, shuffle"] = (
                lambda p, c=codec, lv=level: [
                    blosc2.compress2(
                        p.tobytes(), codec=c, clevel=lv, filters=[blosc2.Filter.SHUFFLE], typesize=1
                    )
                ],
                blosc2.decompress2,
            )
    return out


def _raw_packers() -> dict[str, Callable[[np.ndarray], int]]:
    """Lossless packings of the float32 depth image itself (no encoding): bytes of one image."""
    out: dict[str, Callable[[np.ndarray], int]] = {}
    blosc2 = _optional("blosc2")
    if blosc2 is not None:
        for name, filters in (
            ("shuffle", [blosc2.Filter.SHUFFLE]),
            ("shuffle + bytedelta", [blosc2.Filter.SHUFFLE, blosc2.Filter.BYTEDELTA]),
        ):
            out[f"float32, Blosc2 zstd -5, {name}"] = lambda d, f=filters: len(
                blosc2.compress2(
                    d.tobytes(), codec=blosc2.Codec.ZSTD, clevel=5, filters=f, typesize=4
                )
            )
    h5py = _optional("h5py")
    if h5py is not None:
        out["float32, HDF5 gzip -4 + shuffle"] = lambda d: _h5_bytes(h5py, d)
    return out


def _h5_bytes(h5py: Any, depth: np.ndarray) -> int:
    with tempfile.TemporaryDirectory() as scratch:
        path = Path(scratch) / "d.h5"
        with h5py.File(path, "w") as out:
            out.create_dataset(
                "d", data=depth, compression="gzip", compression_opts=4, shuffle=True
            )
        return path.stat().st_size


def packings(run_dir: Path, presses: int = 16) -> dict[str, dict[str, float]]:
    """Bytes, pack and unpack ms per press of each packing, on ``presses`` touches of a run.

    Every packing is checked to give the planes back bit for bit; the encode step (the exact
    integer field, second differences, byte planes) is timed once, as every packing needs it.
    """
    run = RunDirectory.open(run_dir)
    step = max(1, run.touch_count() // presses)
    touches = [run.read_touch(i) for i in range(0, run.touch_count(), step)][:presses]
    n = len(touches)
    clock = _Clock()
    planes = [encode_depth(t.depth, t.reference)["depth_code"] for t in touches]
    wall, cpu = clock.lap()
    out: dict[str, dict[str, float]] = {
        "encode (every packing)": {"pack_ms": 1e3 * wall / n, "pack_cpu_ms": 1e3 * cpu / n}
    }
    for name, (pack, unpack) in _packers().items():
        clock = _Clock()
        blobs = [pack(p) for p in planes]
        pack_wall, pack_cpu = clock.lap()
        clock = _Clock()
        back = [b"".join(unpack(b) for b in blob) for blob in blobs]
        unpack_wall, unpack_cpu = clock.lap()
        if any(a != p.tobytes() for a, p in zip(back, planes, strict=True)):
            raise AssertionError(f"{name} did not give the planes back")
        size = float(np.mean([sum(len(b) for b in blob) for blob in blobs]))
        out[name] = {
            "bytes": size,
            "pack_ms": 1e3 * pack_wall / n,
            "pack_cpu_ms": 1e3 * pack_cpu / n,
            "unpack_ms": 1e3 * unpack_wall / n,
            "unpack_cpu_ms": 1e3 * unpack_cpu / n,
        }
    out[_CODEC_ROW] = _codec_row(touches)
    for name, measure in _raw_packers().items():
        out[name] = {"bytes": float(np.mean([measure(t.depth) for t in touches]))}
    return out


_CODEC_ROW = "touch codec: encode + bzip2 per plane in threads (stored, encode included)"


def _codec_row(touches: list[Any]) -> dict[str, float]:
    """The touch codec as a touch file stores it: the encoding and its packing, both ways."""
    n = len(touches)
    clock = _Clock()
    encoded = [encode_depth(t.depth, t.reference, packed=True) for t in touches]
    pack_wall, pack_cpu = clock.lap()
    clock = _Clock()
    back = [decode_depth(e, t.reference) for e, t in zip(encoded, touches, strict=True)]
    unpack_wall, unpack_cpu = clock.lap()
    for depth, touch in zip(back, touches, strict=True):
        if not np.array_equal(depth.view(np.uint32), touch.depth.view(np.uint32)):
            raise AssertionError("the touch codec did not give a depth image back")
    return {
        "bytes": float(np.mean([e[PLANES_KEY].size for e in encoded])),
        "pack_ms": 1e3 * pack_wall / n,
        "pack_cpu_ms": 1e3 * pack_cpu / n,
        "unpack_ms": 1e3 * unpack_wall / n,
        "unpack_cpu_ms": 1e3 * unpack_cpu / n,
    }


def sources() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """One bead press from the testbed (as is, and quantized to 0.01 mm) and the synthetic rig."""
    from palpate.hardware.synthetic import SyntheticFrameSource, depth_from_frames

    plate = BeadConfiguration.read(asset_path("configurations", "c01.txt"))
    found = {}
    for name, sensor in (
        ("testbed (float32, unquantized)", SensorParams()),
        ("testbed quantized to 0.01 mm", SensorParams(quantization_mm=0.01)),
    ):
        with SimRig(plate, seed=0, sensor=sensor) as rig:
            touch = rig.press(*BEAD_PRESS)
        found[name] = (touch.depth, touch.reference)
    camera = SyntheticFrameSource(lambda: (0.0, 0.0, 0.0), truth=plate)
    reference_frame = camera.reference_image
    frame = camera.render(BEAD_PRESS[0], BEAD_PRESS[1], 1.0)  # dome tip 1 mm above the plate
    depth = depth_from_frames(frame, reference_frame)
    found["synthetic rig camera"] = (depth, depth_from_frames(reference_frame, reference_frame))
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", default="8,16,128")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument(
        "--packings",
        type=Path,
        metavar="RUN_DIR",
        help="only compare ways to pack the encoded depth planes, on the touches of RUN_DIR "
        "(a run with images), into benchmarks/results/storage_packings.json",
    )
    parser.add_argument(
        "--writes",
        type=Path,
        metavar="RUN_DIR",
        help="only time writing 20 touches of RUN_DIR (with images) in each format, into "
        "benchmarks/results/storage_writes_NCPU.json",
    )
    parser.add_argument(
        "--cpus", type=int, help="run on this many CPUs (sched_setaffinity; default: all)"
    )
    args = parser.parse_args()
    if args.cpus is not None:
        os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[: args.cpus])
    cpus = len(os.sched_getaffinity(0))
    if args.packings is not None:
        name = "storage_packings.json" if args.cpus is None else f"storage_packings_{cpus}cpu.json"
        load_before = _load()
        rows = packings(args.packings)
        _print_packings(rows, DEFAULT_OUT.with_name(name), cpus, [load_before, _load()])
        return
    if args.writes is not None:
        _print_writes(args.writes, DEFAULT_OUT.with_name(f"storage_writes_{cpus}cpu.json"), cpus)
        return
    load_before = _load()
    with tempfile.TemporaryDirectory() as scratch:
        formats = runs(Budget.parse(args.budget), Path(scratch))
    candidates = {name: encodings(*pair) for name, pair in sources().items()}
    before, after = formats["format-1"], formats["current"]
    result = {
        "machine": platform.platform(),
        "budget": args.budget,
        "run_format_version": journal.RUN_FORMAT_VERSION,
        "cpus": cpus,
        "load_average_1_5_15": [load_before, _load()],
        "formats": formats,
        "ratio_touch_bytes": before["touch_bytes_per_press"] / after["touch_bytes_per_press"],
        "ratio_run_bytes": before["run_bytes"] / after["run_bytes"],
        "encodings": candidates,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"{cpus} CPUs, load average {result['load_average_1_5_15']}")
    print(
        f"{'format':14s} {'bytes/press':>12s} {'run MB':>8s} {'write ms':>9s} {'(cpu)':>6s} "
        f"{'read ms':>8s} {'(cpu)':>6s}"
    )
    for name, row in formats.items():
        print(
            f"{name:14s} {row['touch_bytes_per_press']:12.0f} {row['run_bytes'] / 1e6:8.1f} "
            f"{1e3 * row['write_s_per_press']:9.1f} {1e3 * row['write_cpu_s_per_press']:6.1f} "
            f"{1e3 * row['read_s_per_press']:8.1f} {1e3 * row['read_cpu_s_per_press']:6.1f}"
        )
    print(
        f"touches {result['ratio_touch_bytes']:.2f}x smaller, run {result['ratio_run_bytes']:.2f}x"
    )
    print(f".rrd of the run (palpate view): {after.get('rrd_bytes')} bytes")
    for source, rows in candidates.items():
        print(f"\n{source}")
        for name, row in rows.items():
            print(f"  {name:48s} {row['bytes']:9d} B  exact {row['exact']}")
    print(f"\nwrote {args.out}")


def _print_writes(run_dir: Path, out: Path, cpus: int) -> None:
    load_before = _load()
    with tempfile.TemporaryDirectory() as scratch:
        times = _write_times(run_dir, Path(scratch), rounds=3)
    rows = {
        name: {k.replace("_s", "_ms"): 1e3 * v for k, v in row.items()}
        for name, row in times.items()
    }
    load = [load_before, _load()]
    record = {"machine": platform.platform(), "cpus": cpus, "load_average_1_5_15": load}
    out.write_text(json.dumps({**record, "writes_per_press": rows}, indent=2) + "\n")
    print(f"{cpus} CPUs, load average before and after {load}")
    for name, row in rows.items():
        print(
            f"{name:14s} write {row['write_ms']:7.1f} ms (least {row['write_ms_min']:6.1f}), "
            f"cpu {row['write_cpu_ms']:7.1f} ms (least {row['write_cpu_ms_min']:6.1f}, "
            f"median {row['write_cpu_ms_median']:6.1f})"
        )
    print(f"wrote {out}")


def _print_packings(
    rows: dict[str, dict[str, float]], out: Path, cpus: int, load: list[list[float]]
) -> None:
    record = {"machine": platform.platform(), "cpus": cpus, "load_average_1_5_15": load}
    out.write_text(json.dumps({**record, "packings": rows}, indent=2) + "\n")
    print(f"{cpus} CPUs, load average before and after {load}")
    print(
        f"{'packing':44s} {'bytes':>9s} {'pack ms':>8s} {'(cpu)':>6s} "
        f"{'unpack ms':>9s} {'(cpu)':>6s}"
    )
    nan = float("nan")
    for name, row in rows.items():
        size = f"{row['bytes']:9.0f}" if "bytes" in row else f"{'':9s}"
        times = (
            f"{row.get('pack_ms', nan):8.1f} {row.get('pack_cpu_ms', nan):6.1f} "
            f"{row.get('unpack_ms', nan):9.1f} {row.get('unpack_cpu_ms', nan):6.1f}"
        )
        print(f"{name[:44]:44s} {size} {times}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
