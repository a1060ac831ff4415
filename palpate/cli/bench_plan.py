"""What ``palpate bench`` runs: the plan its options describe, over the one its sweep recorded.

A rerun takes every setting from ``sweep.json``; episode options given again must agree.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from palpate.cli.options import (
    EpisodeRequest,
    configuration_path,
    episode_request,
    foam_calibration,
    refuse_disagreements,
)
from palpate.explore.errors import ConfigurationError
from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.settings import Budget
from palpate.explore.sweeps.experiment import SweepPlan, recorded_plan

__all__ = ["QUICK", "foam_of", "replay_source", "sweep_plan"]

QUICK = "8,16,32"
_DEFAULT_POLICIES = "proposed,random"
_DEFAULT_SEEDS = 3


def sweep_plan(args: argparse.Namespace) -> tuple[SweepPlan, dict[str, Any]]:
    """The plan to run and its origin (the replay it runs on, if any).

    Options left out come from the plan the sweep directory recorded (or the defaults); the
    configurations, policies and seeds given define what runs (a sweep may grow), the episode
    options given must agree with the recorded ones.

    Raises:
        ConfigurationError: Options that contradict each other or the recorded sweep.
    """
    if args.quick and args.budget is not None:
        raise ConfigurationError(f"--quick runs the budget {QUICK}: give --budget or --quick")
    if args.seeds is not None and args.seeds < 1:
        raise ConfigurationError(f"--seeds must be at least 1, got {args.seeds}")
    if args.replay and args.configs:
        raise ConfigurationError("--replay brings its own plate: leave --configs out")
    recorded, origin = recorded_plan(args.out)
    # Absolute: a worker, or a rerun from another directory, finds the recording all the same.
    replay = str(Path(args.replay).absolute()) if args.replay else origin.get("replay")
    if replay and getattr(args, "foam", None) is not None:
        raise ConfigurationError(
            "--foam calibrates the simulated testbed; a replay answers from its recording"
        )
    foam = foam_calibration(args, origin.get("foam"))
    if recorded is not None:
        _agree(args, recorded, origin)
    plan = SweepPlan(
        _configurations(args, recorded, replay),
        _policies(args, recorded),
        _seeds(args, recorded),
        *_fixed(args, recorded),
    )
    if replay:
        origin = {"replay": str(replay), "replay_radius": _radius(args, origin)}
    else:  # the default calibration is not written, as before there was a choice
        origin = {} if foam == foam_calibration(argparse.Namespace()) else {"foam": foam}
    return plan, origin


def _agree(args: argparse.Namespace, recorded: SweepPlan, origin: dict[str, Any]) -> None:
    extra = []
    if args.quick and recorded.budget != Budget.parse(QUICK, recorded.budget.variance_stop):
        extra.append(f"--budget {_budget_text(recorded.budget)} (not --quick)")
    given = (str(args.replay), str(Path(args.replay).absolute())) if args.replay else ()
    if args.replay and origin.get("replay") not in (None, *given):
        extra.append(f"--replay {origin['replay']}")
    recorded_foam = foam_calibration(argparse.Namespace(), origin.get("foam"))
    if not origin.get("replay") and foam_calibration(args, recorded_foam) != recorded_foam:
        extra.append(f"--foam {recorded_foam}")
    refuse_disagreements(args, _request(recorded), f"the sweep in {args.out}", "rerun", extra)


def _request(plan: SweepPlan) -> EpisodeRequest:
    """The recorded plan as one episode's request (the options every episode shares)."""
    ruled = [p for p in plan.policies if p.method.uses_rule] or list(plan.policies)
    return EpisodeRequest(0, plan.budget, plan.settings, ruled[0])


def _budget_text(budget: Budget) -> str:
    return f"{budget.prior},{budget.exploration},{budget.mapping}"


def _configurations(
    args: argparse.Namespace, recorded: SweepPlan | None, replay: str | None
) -> dict[str, str]:
    if replay:
        from palpate.explore.runs.journal import RunDirectory

        run = RunDirectory.open(replay)
        return {f"replay-{run.path.name}": str(run.config.get("plate") or "")}
    if args.configs is None and recorded is not None:
        return dict(recorded.configurations)
    plates = plate_texts(args.configs)
    return dict(list(plates.items())[:3]) if args.quick else plates


def plate_texts(spec: str | None) -> dict[str, str]:
    """Plate texts by name: bundled names, files, and the sets ``bundled`` and ``heldout``.

    Each plate is read and written back in its canonical form, so that a comment edited in a
    plate file does not count as another plate, and a malformed one fails here (with its file
    and line), not in a worker.
    """
    from palpate.sim.families import HELDOUT_SEED, family_set
    from palpate.sim.plate import BeadConfiguration, bundled_configurations

    plates: dict[str, str] = {}
    for item in [c.strip() for c in (spec or "bundled").split(",") if c.strip()]:
        if item == "bundled":
            paths = bundled_configurations()
            plates |= {path.stem: BeadConfiguration.read(path).to_text() for path in paths}
        elif item == "heldout":
            plates |= {n: c.to_text() for n, c in family_set(HELDOUT_SEED, 2).items()}
        else:
            path = configuration_path(item)
            plates[path.stem] = BeadConfiguration.read(path).to_text()
    if not plates:
        raise ConfigurationError(f"--configs names no configuration: {spec!r}")
    return plates


def policy_names(text: str) -> list[str]:
    """Method names from ``--policies`` (``all``: every one)."""
    from palpate.explore.method.catalog import METHODS

    text = ",".join(METHODS) if text.strip() == "all" else text
    names = [name.strip() for name in text.split(",") if name.strip()]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigurationError(f"--policies names {', '.join(twice)} twice")
    return names


def _policies(args: argparse.Namespace, recorded: SweepPlan | None) -> list[PolicySpec]:
    if args.policies is None and recorded is not None:
        return list(recorded.policies)
    names = policy_names(args.policies or _DEFAULT_POLICIES)
    if recorded is not None:  # the prior and rule the sweep recorded, unless given (and equal)
        base = _request(recorded).policy
        prior, rule = args.prior or base.prior, args.rule or base.rule
        return [PolicySpec(name, prior=prior, rule=rule) for name in names]
    return [episode_request(args, name, None, False, save_images=False).policy for name in names]


def _seeds(args: argparse.Namespace, recorded: SweepPlan | None) -> range | list[int]:
    if args.seeds is not None:
        return range(args.seeds)
    if recorded is not None:
        return list(recorded.seeds)
    return range(1 if args.quick else _DEFAULT_SEEDS)


def _fixed(args: argparse.Namespace, recorded: SweepPlan | None) -> tuple[Budget, Any]:
    if recorded is not None:
        return recorded.budget, recorded.settings
    request = episode_request(args, "proposed", None, False, save_images=False)
    budget = request.budget
    if args.quick:
        budget = Budget.parse(QUICK, budget.variance_stop)
    # The plan's settings are the given ones; each method adds its own (`PolicySpec.settings`).
    return budget, request.settings


def _radius(args: argparse.Namespace, origin: dict[str, Any]) -> float | None:
    return args.replay_radius if args.replay_radius is not None else origin.get("replay_radius")


def foam_of(origin: dict[str, Any]) -> str:
    """The foam calibration a simulated sweep runs under, from its origin."""
    return foam_calibration(argparse.Namespace(), origin.get("foam"))


def replay_source(origin: dict[str, Any]) -> Path | None:
    """The recording a sweep replays, from its origin (None: the simulated testbed)."""
    return Path(origin["replay"]) if origin.get("replay") else None
