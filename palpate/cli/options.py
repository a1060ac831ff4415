"""What the episode subcommands share: their options, and the episode those options describe.

A resumed run takes every setting from its run directory; options given again must agree.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import math
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from palpate.explore.errors import ConfigurationError, DataError, StorageError
from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.gp import DEFAULT_THETA, GPParams
from palpate.explore.method.perception import PerceptionParams
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.runs.results import StepRecord
from palpate.explore.seeding import check_seed

__all__ = [
    "EpisodeRequest",
    "Progress",
    "add_episode_options",
    "add_foam_option",
    "add_repress_option",
    "configuration_path",
    "episode_request",
    "foam_calibration",
    "option_words",
    "plural",
    "policy_spec",
    "recorded_presses",
    "refuse_disagreements",
    "refuse_gap",
    "stopped_by_storage",
    "storage_message",
    "writable_directory",
]

# The defaults of the episode options; they stand at None in the parser so that a resumed run
# can tell an option given again from one left out.
DEFAULTS: dict[str, Any] = {
    "seed": 0,
    "budget": "8,16,128",
    "variance_stop": None,
    "prior": "sobol",
    "rule": "pareto",
    "eps": 1.55,
    "min_area": 4.0,
    "theta": ",".join(f"{v:g}" for v in DEFAULT_THETA),
    "fixed_theta": False,
}


def add_episode_options(parser: argparse.ArgumentParser, seed: bool = True) -> None:
    """Options every subcommand that runs episodes shares (``--seed`` when it runs one)."""
    if seed:
        parser.add_argument("--seed", type=int, help="episode (and simulator) seed (default 0)")
    parser.add_argument(
        "--budget",
        metavar="P,E,M",
        help="presses of prior, exploration and mapping (default 8,16,128, the paper's)",
    )
    parser.add_argument(
        "--variance-stop",
        type=float,
        metavar="S",
        help="end exploration early once the mean latent variance drops below S",
    )
    parser.add_argument(
        "--prior", choices=["sobol", "halton", "lhs", "random"], help="prior plan (sobol)"
    )
    parser.add_argument(
        "--rule",
        metavar="RULE",
        help="choice among candidates: pareto (default), weighted[:W], objective, discrepancy",
    )
    parser.add_argument("--eps", type=float, help="deformation threshold, mm (default 1.55)")
    parser.add_argument("--min-area", type=float, help="smallest cluster, mm^2 (default 4)")
    parser.add_argument(
        "--theta",
        metavar="L,A",
        help=f"GP kernel length (mm) and amplitude to start from (default {DEFAULTS['theta']})",
    )
    parser.add_argument(
        "--fixed-theta",
        action="store_true",
        default=None,
        help="keep --theta instead of fitting it to the marginal likelihood at every press",
    )


def add_foam_option(parser: argparse.ArgumentParser) -> None:
    """``--foam``: the simulated sensor's contact calibration (`palpate.sim.calibration`)."""
    parser.add_argument(
        "--foam",
        metavar="NAME",
        help="the testbed foam's calibration: paper (default; tuned to the paper's figures) or "
        "reference (fitted to the finite-element reference press, a wider footprint)",
    )


def foam_calibration(args: argparse.Namespace, recorded: str | None = None) -> str:
    """The calibration ``--foam`` names (else ``recorded``, else the default), checked.

    Raises:
        ConfigurationError: An unknown name, or one that disagrees with ``recorded``.
    """
    from palpate.sim.calibration import CALIBRATIONS, DEFAULT_CALIBRATION

    given = getattr(args, "foam", None)
    if given is not None and given not in CALIBRATIONS:
        raise ConfigurationError(f"--foam takes {' or '.join(CALIBRATIONS)}, got {given!r}")
    return given or recorded or DEFAULT_CALIBRATION


def _option(args: argparse.Namespace, name: str) -> Any:
    value = getattr(args, name, None)
    return DEFAULTS[name] if value is None else value


def _theta(text: str) -> tuple[float, float]:
    try:
        length, amplitude = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigurationError(
            f"--theta takes LENGTH_MM,AMPLITUDE (e.g. 30,15), got {text!r}"
        ) from None
    if not (0 < length < math.inf and 0 < amplitude < math.inf):
        raise ConfigurationError(f"--theta takes two finite numbers above 0, got {text!r}")
    return length, amplitude


def _non_negative(args: argparse.Namespace, name: str) -> float:
    """The option ``name`` as a finite number >= 0, refused under its own ``--name``."""
    value = float(_option(args, name))
    if not 0 <= value < math.inf:
        option = "--" + name.replace("_", "-")
        raise ConfigurationError(f"{option} must be a finite number >= 0, got {value:g}")
    return value


def _budget(args: argparse.Namespace) -> Budget:
    return Budget.parse(_option(args, "budget"), _option(args, "variance_stop"), "--budget")


def _settings(args: argparse.Namespace, save_images: bool) -> EpisodeSettings:
    return EpisodeSettings(
        perception=PerceptionParams(_non_negative(args, "eps"), _non_negative(args, "min_area")),
        gp=GPParams(
            theta=_theta(_option(args, "theta")), optimize=not _option(args, "fixed_theta")
        ),
        save_images=save_images,
    )


def policy_spec(name: str, args: argparse.Namespace) -> PolicySpec:
    """The policy ``name`` with the prior and rule options (the one policy factory)."""
    return PolicySpec(name, prior=_option(args, "prior"), rule=_option(args, "rule"))


@dataclass(frozen=True)
class EpisodeRequest:
    """One episode as the command line asks for it.

    Attributes:
        seed: The episode's seed.
        budget: Presses per phase.
        settings: Episode settings.
        policy: The policy.
        resume: Whether the run directory holds the episode to continue.
    """

    seed: int
    budget: Budget
    settings: EpisodeSettings
    policy: PolicySpec
    resume: bool = False

    def to_json(self) -> dict[str, Any]:
        """A JSON form (a run directory's origin keeps it until ``run.json`` exists)."""
        return {
            "seed": self.seed,
            "budget": self.budget.to_json(),
            "settings": self.settings.to_json(),
            "policy": asdict(self.policy),
        }

    @classmethod
    def from_json(cls, value: dict[str, Any], save_images: bool, where: str) -> EpisodeRequest:
        """Read a request written by `to_json` (``where`` names it in errors)."""
        try:
            return cls(
                int(value["seed"]),
                Budget.from_json(value["budget"]),
                EpisodeSettings.from_json(value["settings"], save_images),
                PolicySpec(**value["policy"]),
            )
        except (KeyError, TypeError, ValueError) as error:
            raise DataError(f"{where}: unreadable settings ({error})") from None


def episode_request(
    args: argparse.Namespace,
    policy: str,
    run_dir: Path | None,
    resume: bool,
    save_images: bool,
    check: bool = True,
) -> EpisodeRequest:
    """The episode the options describe, or (``resume``) the one recorded in ``run_dir``.

    Args:
        args: The parsed options.
        policy: The policy's name (unless recorded).
        run_dir: The run directory.
        resume: Take the episode recorded in ``run_dir``.
        save_images: Store depth images.
        check: Refuse options given again that disagree with the recorded run (without it,
            the caller checks them, with its own options beside).

    Raises:
        ConfigurationError: Options given again disagree with the recorded run (all are named).
    """
    if resume and run_dir is not None and RunDirectory.holds_run(run_dir):
        return _recorded_request(args, run_dir, save_images, check)
    spec = policy_spec(policy, args)
    settings = spec.settings(_settings(args, save_images))  # a fixed method adds its fixes
    seed = check_seed(_option(args, "seed"), "--seed")  # before any run directory exists
    return EpisodeRequest(seed, _budget(args), settings, spec)


def _recorded_request(
    args: argparse.Namespace, run_dir: Path, save_images: bool, check: bool
) -> EpisodeRequest:
    run = RunDirectory.open(run_dir)
    config = run.config
    stored = run.stores_images()
    if stored and getattr(args, "no_images", False):
        raise ConfigurationError(
            f"{run_dir} stores every press's depth image; resume it without --no-images (a run "
            "half with images and half without is refused)"
        )
    if stored is not None:
        save_images = stored  # a resume stores what the run stored
    try:
        request = EpisodeRequest(
            int(config["seed"]),
            Budget.from_json(config["budget"]),
            EpisodeSettings.from_json(config["settings"], save_images),
            PolicySpec.from_description(config["policy"]),
            resume=True,
        )
    except (KeyError, TypeError, ValueError) as error:
        raise ConfigurationError(f"{run_dir}/run.json: unreadable settings ({error!r})") from None
    if check:
        refuse_disagreements(args, request, str(run_dir), "resume")
    return request


def refuse_disagreements(
    args: argparse.Namespace,
    request: EpisodeRequest,
    where: str,
    verb: str,
    extra: list[str] | None = None,
) -> None:
    """Refuse episode options given again that disagree with a recorded ``request``, all at once.

    Args:
        args: The parsed options.
        request: What the run or sweep was recorded with.
        where: The directory, for the message.
        verb: What the user does (``resume``, ``rerun``).
        extra: Disagreements of the command's own options, already worded (``--config c02``).

    Raises:
        ConfigurationError: Naming every disagreeing option with its recorded value.
    """
    given = {name for name in DEFAULTS if getattr(args, name, None) is not None}
    recorded = _comparable(request)
    differ = [*(extra or [])] + [
        f"--{name.replace('_', '-')} {_show(recorded[name])}"
        for name in DEFAULTS
        if name in given and _given(args, name) != recorded[name]
    ]
    if differ:
        raise ConfigurationError(
            f"{where} was recorded with {', '.join(differ)}; {verb} without those options "
            "or give the recorded values"
        )


def _comparable(request: EpisodeRequest) -> dict[str, Any]:
    """Each episode option's value in ``request``, in the form `_given` gives it."""
    budget, settings = request.budget, request.settings
    return {
        "seed": request.seed,
        "budget": (budget.prior, budget.exploration, budget.mapping),
        "variance_stop": budget.variance_stop,
        "prior": request.policy.prior,
        "rule": request.policy.rule,
        "eps": settings.perception.eps_mm,
        "min_area": settings.perception.min_area_mm2,
        "theta": settings.gp.theta,
        "fixed_theta": not settings.gp.optimize,
    }


def option_words(request: EpisodeRequest) -> list[str]:
    """The episode options of ``request`` that are not their defaults, as command-line words.

    Given again to a resume they agree with the record (``--policy`` is the method's name;
    its prior and rule follow as options).
    """
    recorded = _comparable(request)
    words = [] if request.policy.name == "proposed" else ["--policy", request.policy.name]
    for name, default in _comparable_defaults().items():
        value = recorded[name]
        if value == default or value is None:
            continue
        flag = "--" + name.replace("_", "-")
        words += [flag] if value is True else [flag, _show(value)]
    return words


def _comparable_defaults() -> dict[str, Any]:
    """Each episode option's default, in the form `_comparable` gives it."""
    budget = Budget.parse(DEFAULTS["budget"])
    return {
        "seed": DEFAULTS["seed"],
        "budget": (budget.prior, budget.exploration, budget.mapping),
        "variance_stop": DEFAULTS["variance_stop"],
        "prior": DEFAULTS["prior"],
        "rule": str(PolicySpec("proposed", rule=DEFAULTS["rule"]).rule),
        "eps": DEFAULTS["eps"],
        "min_area": DEFAULTS["min_area"],
        "theta": _theta(DEFAULTS["theta"]),
        "fixed_theta": DEFAULTS["fixed_theta"],
    }


def _given(args: argparse.Namespace, name: str) -> Any:
    value = getattr(args, name)
    if name == "budget":
        budget = Budget.parse(value, what="--budget")
        return (budget.prior, budget.exploration, budget.mapping)
    if name == "theta":
        return _theta(value)
    if name == "rule":
        return str(PolicySpec("proposed", rule=value).rule)
    return value


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
    return str(value)


def plural(count: int, noun: str, many: str | None = None) -> str:
    """``1 press``, ``2 presses``: the count with its noun in the right number."""
    if count == 1:
        return f"{count} {noun}"
    return f"{count} {many or (noun + 'es' if noun.endswith(('s', 'sh', 'ch')) else noun + 's')}"


def storage_message(error: OSError) -> str:
    """An I/O error's text with the file it concerns (the system leaves it out of a full disk)."""
    text = str(error)
    if error.filename and error.strerror:
        if isinstance(error, FileExistsError) and not Path(error.filename).is_dir():
            return f"{error.filename}: a file stands where a directory must be"
        return f"{error.filename}: {error.strerror}"
    if error.filename and str(error.filename) not in text:
        return f"{error.filename}: {error.strerror or text}"
    return text


def _storage_advice(error: OSError) -> str:
    """What to do about a failed write before continuing (room only when room is the cause)."""
    cause = error.__cause__
    number = error.errno or (cause.errno if isinstance(cause, OSError) else None)
    if number in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
        return "make room"
    if number in (errno.EACCES, errno.EPERM, errno.EROFS):
        return "make it writable"
    if number in (errno.EEXIST, errno.ENOTDIR, errno.EISDIR):
        return "move what is in the way"
    return "fix that"


def writable_directory(path: Path, option: str = "--out") -> None:
    """Create ``path`` if needed and check that files can be written there, before anything runs.

    A few bytes are written and synced, so that a full disk is found now, not after a press.

    Raises:
        ConfigurationError: ``path`` is a file, or cannot be created or written.
    """
    if path.exists() and not path.is_dir():
        raise ConfigurationError(f"{option} {path} is a file, not a directory")
    probe = path / f".palpate-write-test-{os.getpid()}"
    try:
        path.mkdir(parents=True, exist_ok=True)
        with open(probe, "wb") as out:
            out.write(b"\0" * 4096)
            out.flush()
            os.fsync(out.fileno())
    except OSError as error:
        raise ConfigurationError(
            f"{option} {path}: cannot write there ({error.strerror or error})"
        ) from None
    finally:
        with contextlib.suppress(OSError):  # nothing was created where nothing can be written
            probe.unlink(missing_ok=True)


def recorded_presses(out: Path) -> int:
    """Presses recorded in ``out``: one run directory, or the runs it holds."""
    if RunDirectory.holds_run(out):
        return RunDirectory(out).readable_touches()
    children = sorted(out.iterdir()) if out.is_dir() else []
    return sum(RunDirectory(p).readable_touches() for p in children if RunDirectory.holds_run(p))


def stopped_by_storage(error: OSError, out: Path, command: str) -> StorageError:
    """The one line after a write failed: what failed, what is kept, how to go on."""
    return StorageError(
        f"{storage_message(error)}; {plural(recorded_presses(out), 'press')} recorded in {out}; "
        f"{_storage_advice(error)} and continue with: {command}"
    )


def add_repress_option(parser: argparse.ArgumentParser) -> None:
    """``--repress``: resume past a press missing in the middle by pressing what follows again."""
    parser.add_argument(
        "--repress",
        action="store_true",
        help="when resuming a run with a press missing or damaged in the middle, press the "
        "ones after it again (their files are kept aside in RUN_DIR/touches/)",
    )


def refuse_gap(run_dir: Path, repress: bool) -> None:
    """Refuse to resume past a press missing in the middle unless ``--repress`` says so.

    Raises:
        DataError: Naming the press, those after it, and the two ways on.
    """
    if repress or not RunDirectory.holds_run(run_dir):
        return
    run = RunDirectory.open(run_dir)
    images = bool(run.stores_images())
    missing = run.readable_touches(images=images)  # a damaged image too
    after = run.touches_after(missing)
    if after:
        raise DataError(
            f"{_unreadable(run, missing, images)}, and {plural(len(after), 'press')} "
            f"recorded after it ({after[0]}-{after[-1]}) cannot be replayed without it; "
            "resuming would press them again (minutes on a live rig): restore the file, or "
            "resume with --repress (their files are kept in touches/set-aside-*)"
        )


def _unreadable(run: RunDirectory, index: int, images: bool) -> str:
    """``touches/00003.npz is missing``, or what is damaged (which may be ``reference.npz``)."""
    path = run.touch_path(index)
    if not path.is_file():
        return f"{path} is missing"
    try:
        run.read_touch(index, images=images)
    except DataError as error:
        return f"{path} cannot be read ({error})"
    return f"{path} is damaged"


def configuration_path(spec: str) -> Path:
    """A plate file by path or by the name of a bundled configuration (``c01`` ... ``c10``)."""
    from palpate.sim.plate import bundled_configurations

    path = Path(spec)
    if path.is_file():
        return path
    bundled = {p.stem: p for p in bundled_configurations()}
    if spec in bundled:
        return bundled[spec]
    if path.is_dir():
        raise ConfigurationError(f"{spec} is a directory, not a plate file")
    raise ConfigurationError(
        f"no plate file {spec!r} and no bundled configuration of that name "
        f"(bundled: {', '.join(sorted(bundled))})"
    )


class Progress:
    """A per-press progress bar on stderr; a line every `LINE_EVERY` presses when not a terminal.

    A log file, a CI job or a notebook gets no bar (tqdm's redraws would fill it), but a long
    run still says that it is alive and how far it is.
    """

    LINE_EVERY = 16

    def __init__(self, total: int, label: str) -> None:
        from tqdm import tqdm

        self.total, self.label = total, label
        self.lines = not sys.stderr.isatty()

        self.bar = tqdm(
            total=total,
            desc=label,
            unit="press",
            leave=False,
            file=sys.stderr,
            disable=None,
            dynamic_ncols=True,
        )
        self.done = 0

    def __call__(self, record: StepRecord) -> None:
        """Count one press and show its phase, training points and CE."""
        self.done += 1
        postfix = {"phase": record.phase, "train": record.n_train}
        if record.metrics is not None:
            postfix["CE"] = f"{record.metrics['ce_clusters']:.3f}"
        self.bar.set_postfix(postfix, refresh=False)
        self.bar.update(1)
        if self.lines and (self.done % self.LINE_EVERY == 0 or self.done == self.total):
            detail = ", ".join(f"{k} {v}" for k, v in postfix.items())
            print(f"{self.label}: {self.done}/{self.total} presses ({detail})", file=sys.stderr)

    def close(self) -> None:
        """Remove the bar."""
        self.bar.close()
