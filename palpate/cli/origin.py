"""A run's record of how it was asked for (``origin.json``), written once before its first press.

Its keys are an `EpisodeSpec`'s and the command's own options: a resume takes them all from it,
and the command that continues a run is built from it.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from palpate.cli.options import EpisodeRequest, option_words
from palpate.cli.watching import DEFAULT_SNAPSHOT_EVERY
from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.sweeps.summaries import EpisodeSpec

__all__ = ["RIG_OPTIONS", "RUN_OPTIONS", "RunOrigin", "given_options", "settle_options"]

# The options of each command that shape what it records beside the episode, with what leaving
# one out means. ``--port`` and ``--camera`` are not among them: they name this session's
# connection (a USB port renumbers after a replug), taken from the record when left out.
RUN_OPTIONS: dict[str, Any] = {"no_images": False, "snapshot_every": DEFAULT_SNAPSHOT_EVERY}
RIG_OPTIONS: dict[str, Any] = {
    **RUN_OPTIONS,
    "config": None,
    "replay": None,
    "replay_radius": None,
    "beyond_travel": False,
}
_CONNECTION = ("port", "camera")


@dataclass(frozen=True)
class RunOrigin:
    """How a run was asked for.

    Attributes:
        configuration: The plate's name (None: a rig run without a plate).
        plate: The plate as plate-file text (None: none given).
        request: The episode (None in a rig run's origin recorded before origins held it).
        options: The command's own options (`RUN_OPTIONS`, `RIG_OPTIONS`) and the connection
            (``port``, ``camera``) as first given; empty in origins recorded before.
        order: Where the policy stands among those ``palpate run`` was asked for.
    """

    configuration: str | None
    plate: str | None
    request: EpisodeRequest | None
    options: dict[str, Any] = field(default_factory=dict)
    order: int | None = None

    def to_json(self) -> dict[str, Any]:
        """An `EpisodeSpec`'s keys, then ``options`` (and ``order``)."""
        out: dict[str, Any] = {}
        if self.request is not None:
            request = self.request
            spec = EpisodeSpec(
                self.configuration or "",
                self.plate or "",
                request.policy,
                request.seed,
                request.budget,
                request.settings,
            )
            out = spec.to_json()
        out |= {"configuration": self.configuration, "plate": self.plate}
        out["options"] = dict(self.options)
        if self.order is not None:
            out["order"] = self.order
        return out

    @classmethod
    def from_json(cls, value: dict[str, Any], where: str) -> RunOrigin:
        """Read an origin: this format, or the two recorded before it (read as they are).

        ``palpate run`` had noted ``configuration``, ``plate``, ``request`` and ``order``;
        ``palpate rig`` only ``configuration`` and ``plate``.

        Raises:
            DataError: A part is unreadable (``where`` names the file).
        """
        options = value.get("options", {})
        if not isinstance(options, dict):
            raise DataError(f"{where}: unreadable options ({options!r})")
        save_images = not options.get("no_images", False)
        request = None
        if "request" in value:
            request = EpisodeRequest.from_json(value["request"], save_images, where)
        elif "seed" in value:
            spec = EpisodeSpec.from_json(
                {**value, "configuration": "", "plate": ""}, save_images, where
            )
            request = EpisodeRequest(spec.seed, spec.budget, spec.settings, spec.policy)
        order = value.get("order")
        return cls(
            _text_or_none(value.get("configuration")),
            _text_or_none(value.get("plate")),
            request,
            dict(options),
            order if isinstance(order, int) else None,
        )

    @classmethod
    def read(cls, run_dir: Path) -> RunOrigin | None:
        """The origin ``run_dir`` holds (None: none was recorded)."""
        value = RunDirectory(run_dir).read_origin()
        return cls.from_json(value, f"{run_dir}/origin.json") if value else None

    def write(self, run_dir: Path) -> None:
        """Record it in ``run_dir`` (once: before the run's first press)."""
        RunDirectory(run_dir).write_origin(self.to_json())

    def check(self, request: EpisodeRequest, where: str) -> None:
        """Refuse an origin that does not describe the run ``run.json`` records.

        Raises:
            DataError: Naming the origin file and the parts that differ.
        """
        if self.request is None:
            return
        noted, recorded = self.request.to_json(), request.to_json()
        differ = [part for part in recorded if noted.get(part) != recorded[part]]
        if differ:
            parts = ", ".join(differ)
            raise DataError(
                f"{where} does not describe the run run.json records (it differs in {parts}): "
                "it is another run's, or damaged; restore it, or delete it to resume from "
                "run.json alone"
            )

    def command_words(self, defaults: dict[str, Any]) -> list[str]:
        """The recorded options that are not their defaults, as command-line words."""
        words = [] if self.request is None else option_words(self.request)
        for name, default in defaults.items():
            value = self.options.get(name, default)
            if value == default or value is None:
                continue
            flag = "--" + name.replace("_", "-")
            words += [flag] if value is True else [flag, _word(value)]
        return words


def given_options(args: argparse.Namespace, names: dict[str, Any]) -> dict[str, Any]:
    """The command's own options as this run records them (defaults filled in, paths absolute).

    Raises:
        ConfigurationError: ``--snapshot-every`` below 0 (refused before anything is noted).
    """
    every = getattr(args, "snapshot_every", None)
    if every is not None and every < 0:
        raise ConfigurationError(f"--snapshot-every must be 0 or more, got {every}")
    out = {name: _value(args, name, default) for name, default in names.items()}
    for name in _CONNECTION:
        if getattr(args, name, None) is not None:
            out[name] = _connection(name, getattr(args, name))
    return out


def settle_options(
    args: argparse.Namespace, origin: RunOrigin | None, names: dict[str, Any]
) -> list[str]:
    """Take the recorded options left out into ``args``; the given ones that differ, worded.

    A run recorded before origins kept its options leaves ``args`` as given (its own checks
    then apply).
    """
    if origin is None or not origin.options:
        return []
    differ = []
    for name, default in names.items():
        recorded = origin.options.get(name, default)
        given = _value(args, name, None)
        if given is None or given is False:
            setattr(args, name, recorded)
        elif given != recorded:
            flag = "--" + name.replace("_", "-")
            shown = "" if recorded is True else f" {_word(recorded)}"
            differ.append(f"{flag}{shown}" if recorded not in (None, False) else f"no {flag}")
    for name in _CONNECTION:
        if getattr(args, name, None) is None and name in origin.options:
            setattr(args, name, origin.options[name])
    return differ


def _value(args: argparse.Namespace, name: str, default: Any) -> Any:
    value = getattr(args, name, None)
    if value is None:
        return default
    if name in ("config", "replay"):  # a file: the same from any working directory
        return str(Path(value).absolute())
    return value


def _connection(name: str, value: str) -> str:
    if name == "port":
        from palpate.hardware.emulator.protocol_fake import without_faults

        return without_faults(value)  # a resume must not inject the same fault again
    return value


def _word(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _text_or_none(value: Any) -> str | None:
    return value if isinstance(value, str) else None
