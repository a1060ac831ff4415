"""The named methods palpate compares: a policy, and the classifier and candidates it runs with.

`PolicySpec` names one, so that it travels to sweep workers and into ``run.json``; the paper's
method and baseline keep their names (``proposed``, ``random``) and run exactly as the paper's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from palpate.explore.errors import ConfigurationError
from palpate.explore.method.acquisition import rule_spec, selection_rule
from palpate.explore.method.footprint_search import FootprintSearchPolicy
from palpate.explore.method.information import BaldPolicy, TravelAwarePolicy
from palpate.explore.method.level_set import IlsUcbPolicy, LevelSetPolicy
from palpate.explore.method.policies import (
    PlanningState,
    Policy,
    PolicyWrapper,
    ProposedPolicy,
    RandomPolicy,
)
from palpate.explore.method.raster import RasterPolicy
from palpate.explore.method.search import SearchMapPolicy
from palpate.explore.method.settings import EpisodeSettings

__all__ = ["FIXES", "METHODS", "Fixes", "Method", "PolicySpec", "with_fixes"]


def _paced(**extra: Any) -> Callable[[PolicySpec], Policy]:
    """`search-footprint-paced`'s policy, with ``extra`` set besides.

    The cover's tiles first, and a tile whenever fewer than 0.875 x presses - 6 are pressed.
    """

    def make(spec: PolicySpec) -> Policy:
        return FootprintSearchPolicy(
            cover_first=True, cover_pace=0.875, cover_slack=6.0, name=spec.key, **extra
        )

    return make


@dataclass(frozen=True)
class Fixes:
    """What the fixed methods change in the paper's classifier and candidates.

    ARCHITECTURE.md, "Failure modes and fixes", says why each is there.

    Attributes:
        prior_probability: Presence probability far from every press (the paper's zero mean
            gives 0.5 there, a false positive over most of an unexplored plate).
        length_prior: Log-normal hyperprior on the kernel length, (median mm, sd of the log).
        amplitude_prior: Log-normal hyperprior on the kernel amplitude, (median, sd of the log).
        candidates_in_region: Press only where the rig says objects can be.
    """

    prior_probability: float = 0.2
    length_prior: tuple[float, float] = (15.0, 0.5)
    amplitude_prior: tuple[float, float] = (3.0, 0.5)
    candidates_in_region: bool = True

    def apply(self, settings: EpisodeSettings) -> EpisodeSettings:
        """``settings`` with the fixes in."""
        gp = dataclasses.replace(
            settings.gp,
            prior_probability=self.prior_probability,
            length_prior=self.length_prior,
            amplitude_prior=self.amplitude_prior,
        )
        return dataclasses.replace(settings, gp=gp, candidates_in_region=self.candidates_in_region)

    def values(self) -> dict[str, Any]:
        """The settings the fixes own, by dotted name, at the fixes' values."""
        return _owned(self.apply(_PAPER))

    def held_by(self, settings: EpisodeSettings) -> bool:
        """Whether ``settings`` already has every fix in."""
        return _owned(settings) == self.values()

    def require(self, settings: EpisodeSettings, method: str) -> EpisodeSettings:
        """``settings`` with the fixes in, refusing a fix-owned setting set to another value.

        A setting the fixes own may be left at the paper's value (the fix replaces it) or
        already at the fix's; any other value would silently be a different method.

        Args:
            settings: The settings a caller gives.
            method: The method's name, for the message.

        Raises:
            ConfigurationError: Naming every conflicting setting, its value and the fix's.
        """
        paper, fixed, given = _owned(_PAPER), self.values(), _owned(settings)
        conflicts = [
            f"{name}={given[name]!r} (the method's is {fixed[name]!r})"
            for name in given
            if given[name] != paper[name] and given[name] != fixed[name]
        ]
        if conflicts:
            raise ConfigurationError(
                f"{method} runs with its own fixes, but the settings give {', '.join(conflicts)}; "
                "leave those at the paper's values, or run the paper's method with your settings"
            )
        return self.apply(settings)


_PAPER = EpisodeSettings()


def _owned(settings: EpisodeSettings) -> dict[str, Any]:
    """The settings `Fixes` owns, by dotted name."""
    gp = settings.gp
    return {
        "gp.prior_probability": gp.prior_probability,
        "gp.length_prior": None if gp.length_prior is None else tuple(gp.length_prior),
        "gp.amplitude_prior": None if gp.amplitude_prior is None else tuple(gp.amplitude_prior),
        "candidates_in_region": settings.candidates_in_region,
    }


FIXES = Fixes()


def with_fixes(settings: EpisodeSettings) -> EpisodeSettings:
    """``settings`` with the `FIXES` of the fixed methods."""
    return FIXES.apply(settings)


@dataclass(frozen=True)
class Method:
    """One named method.

    Attributes:
        summary: What it does, in a line.
        make: Builds its policy from the spec (prior plan, selection rule, name).
        fixed: Runs with `FIXES` (else with the settings as given: the paper's by default).
        uses_rule: Takes the prior plan and selection rule options.
    """

    summary: str
    make: Callable[[PolicySpec], Policy]
    fixed: bool
    uses_rule: bool = False


def _proposed(spec: PolicySpec) -> Policy:
    return ProposedPolicy(prior=spec.prior, rule=selection_rule(spec.rule), name=spec.key)


def _straddle(exploration: str) -> Callable[[PolicySpec], Policy]:
    """The paper's Pareto choices with straddle for mapping (and ``exploration`` before it)."""

    def make(spec: PolicySpec) -> Policy:
        return ProposedPolicy(
            prior=spec.prior,
            rule=selection_rule(spec.rule),
            name=spec.key,
            mapping_objective="straddle",
            exploration_objective=exploration,
        )

    return make


METHODS: dict[str, Method] = {
    "proposed": Method(
        "the paper's method: Sobol prior, Pareto choices over (-variance | -p, discrepancy)",
        _proposed,
        fixed=False,
        uses_rule=True,
    ),
    "random": Method(
        "the paper's baseline: random prior, then uniform over the candidate grid",
        lambda spec: RandomPolicy(name=spec.key),
        fixed=False,
    ),
    "proposed-fixed": Method(
        "the paper's acquisition with the fixes (prior mean, hyperpriors, object region)",
        _proposed,
        fixed=True,
        uses_rule=True,
    ),
    "proposed-lse": Method(
        "the fixed paper's exploration, then straddle presses (1.96 sigma - |mu|) for mapping",
        _straddle("variance"),
        fixed=True,
        uses_rule=True,
    ),
    "lse-cd": Method(
        "straddle (1.96 sigma - |mu|) against the discrepancy, Pareto as the paper, throughout",
        _straddle("straddle"),
        fixed=True,
        uses_rule=True,
    ),
    "random-fixed": Method(
        "uniform over the object region, with the fixed classifier",
        lambda spec: RandomPolicy(name=spec.key),
        fixed=True,
    ),
    "lse": Method(
        "straddle level-set estimation (Bryan 2005): 1.96 sigma - |mu|",
        lambda spec: LevelSetPolicy(prior=spec.prior, name=spec.key),
        fixed=True,
    ),
    "ils-ucb": Method(
        "ILS-UCB (Garg 2016): (1 - g) sigma - g |mu - h|, g = 0.5, h at p = 0.5",
        lambda spec: IlsUcbPolicy(prior=spec.prior, name=spec.key),
        fixed=True,
    ),
    "bald": Method(
        "BALD (Houlsby 2011): the label's expected information about the latent map",
        lambda spec: BaldPolicy(prior=spec.prior, name=spec.key),
        fixed=True,
    ),
    "travel": Method(
        "BALD information per second of rig time (travel included)",
        lambda spec: TravelAwarePolicy(prior=spec.prior, name=spec.key),
        fixed=True,
    ),
    "cover": Method(
        "coverage search: a 17 mm cover of the holes ordered by expected new beads per press, "
        "lone detections confirmed",
        lambda spec: SearchMapPolicy(map_weight=0.0, name=spec.key),
        fixed=True,
    ),
    "search-map": Method(
        "coverage search, then a found group's boundary by expected gain until it is resolved, "
        "lone detections confirmed",
        lambda spec: SearchMapPolicy(name=spec.key),
        fixed=True,
    ),
    "search-footprint": Method(
        "search-map with probabilistic clearing from the measured footprint P(felt | d): every "
        "press gains the expected new groups' objects it would feel; no hard clear radius",
        lambda spec: FootprintSearchPolicy(name=spec.key),
        fixed=True,
    ),
    "search-footprint-inside": Method(
        "search-footprint that also presses across a found group's likely inside (the raster's "
        "rows across a block) besides resolving its boundary",
        lambda spec: FootprintSearchPolicy(inside_weight=0.35, name=spec.key),
        fixed=True,
    ),
    "search-footprint-cover": Method(
        "search-footprint that searches on the cover's tiles until each is pressed, then takes "
        "the footprint's second looks (measured on tuning plates only, after the third set)",
        lambda spec: FootprintSearchPolicy(cover_first=True, name=spec.key),
        fixed=True,
    ),
    "search-footprint-paced": Method(
        "search-footprint that searches on the cover's tiles first and keeps the raster's "
        "guarantee at a pace (a tile whenever fewer than 0.875 x presses - 6 are pressed), "
        "ordered by the search gain (tuned on tuning plates only, after the third set)",
        _paced(),
        fixed=True,
    ),
    "search-footprint-mapped": Method(
        "search-footprint-paced whose mapping takes the pace's slack: while a found group's "
        "boundary is open and the search is not behind the pace, the press maps it (measured "
        "on tuning plates, after the sixth set: in -paced a fresh tile outbids the mapping "
        "during most of the cover)",
        _paced(map_in_slack=True),
        fixed=True,
    ),
    "search-footprint-late": Method(
        "search-footprint-paced whose mapping takes the pace's slack after +32 only (from the "
        "41st press): -paced until then, press for press; then a found group's open boundary "
        "is mapped while the search keeps the pace (measured on tuning plates, after the "
        "eighth set: at +64 the raster's AP was ahead on the shapes larger than a hole)",
        _paced(map_in_slack=True, map_in_slack_from=40),
        fixed=True,
    ),
    "search-footprint-sites": Method(
        "search-footprint-paced whose mapping also presses beside a found group until the "
        "classifier's p is below 0.5 at each neighbouring hole no press felt (the map drawn on "
        "the holes agrees with the presses; measured on tuning plates only, after the fifth set: "
        "it presses as -paced does in most pairs)",
        _paced(site_stop=True),
        fixed=True,
    ),
    "search-footprint-release": Method(
        "search-footprint with a lower worth of mapping (map_weight 0.15): a found group's "
        "boundary waits until fresh ground pays less, so presses go to the search sooner "
        "(tuned on tuning plates only, after the third set)",
        lambda spec: FootprintSearchPolicy(map_weight=0.15, name=spec.key),
        fixed=True,
    ),
    "raster": Method(
        "a lawn-mower raster at two hole pitches (17 mm), as a user would press by hand",
        lambda spec: RasterPolicy(name=spec.key),
        fixed=True,
    ),
}


@dataclass(frozen=True)
class PolicySpec:
    """A method by name and options, so that it can travel to a worker and into JSON.

    Attributes:
        name: A key of `METHODS`.
        prior: Prior sampling plan (``sobol``, ``halton``, ``lhs``, ``random``).
        rule: Selection rule of the methods that take one (`selection_rule`).
        label: Name in tables and figures; defaults to ``name`` (plus prior and rule when the
            method takes them and they are not the default).
    """

    name: str = "proposed"
    prior: str = "sobol"
    rule: str = "pareto"
    label: str | None = None

    def __post_init__(self) -> None:
        if self.name not in METHODS:
            raise ConfigurationError(
                f"unknown policy {self.name!r}; use one of {', '.join(METHODS)}"
            )
        selection_rule(self.rule)

    @property
    def method(self) -> Method:
        """The method."""
        return METHODS[self.name]

    @property
    def key(self) -> str:
        """The policy's name in tables, figures and sweep paths."""
        if self.label:
            return self.label
        if self.method.uses_rule and (self.rule != "pareto" or self.prior != "sobol"):
            return f"{self.name}-{self.prior}-{self.rule.replace(':', '')}"
        return self.name

    def build(self) -> Policy:
        """Make the policy; it carries the method's settings and names the method.

        `run_episode` runs it with the method's settings (`settings_for`), and a loop that
        gives it a planning state built with other settings is refused, so the fixes of a
        fixed method cannot be dropped. The paper's methods carry none (they run with the
        settings given, the paper's by default).
        """
        return _Named(self.name, self.method.make(self), FIXES if self.method.fixed else None)

    def settings(self, base: EpisodeSettings) -> EpisodeSettings:
        """The settings this method runs with, from the ones a run or sweep gives.

        Raises:
            ConfigurationError: ``base`` sets a setting the method's fixes own to another value.
        """
        return FIXES.require(base, self.name) if self.method.fixed else base

    @classmethod
    def from_description(cls, description: Mapping[str, Any]) -> PolicySpec:
        """The spec of a policy from its ``describe()`` (as a run's ``run.json`` holds it).

        Raises:
            ConfigurationError: The description is not one of a method this palpate knows.
        """
        name = str(description.get("name", ""))
        prior = str(description.get("prior", "sobol"))
        rule = rule_spec(dict(description["rule"])) if "rule" in description else "pareto"
        if prior == "random" and description.get("class") == "RandomPolicy":
            prior = "sobol"  # a random policy's prior is always random; not an option
        method = description.get("method")
        if method is None:  # runs recorded before methods were named
            method = {"ProposedPolicy": "proposed", "RandomPolicy": "random"}.get(
                str(description.get("class"))
            )
        if method not in METHODS:
            raise ConfigurationError(f"unknown policy in the run directory: {dict(description)}")
        spec = cls(str(method), prior, rule)
        return spec if spec.key == name else dataclasses.replace(spec, label=name)


class _Named(PolicyWrapper):
    """A method's policy, described with the method's name beside its own description."""

    def __init__(self, method: str, policy: Policy, fixes: Fixes | None = None) -> None:
        super().__init__(policy)
        self.method = method
        self.fixes = fixes

    def episode_settings(self, base: EpisodeSettings) -> EpisodeSettings:
        """``base`` with the method's fixes in (unchanged for the paper's methods).

        Raises:
            ConfigurationError: ``base`` sets a setting the fixes own to another value.
        """
        return base if self.fixes is None else self.fixes.require(base, self.method)

    def choose(self, state: PlanningState) -> tuple[float, float]:
        """Return the next press (x, y) mm.

        Raises:
            ConfigurationError: The state's episode runs without the method's fixes.
        """
        settings = state.settings
        if self.fixes is not None and settings is not None and not self.fixes.held_by(settings):
            raise ConfigurationError(
                f"{self.method} needs its fixes in the episode's settings (gp prior probability, "
                "hyperpriors, candidates in the object region); build the episode with "
                f"PolicySpec({self.method!r}).settings(...) or run it with run_episode"
            )
        return self.policy.choose(state)

    def describe(self) -> dict[str, Any]:
        """The policy's description and ``"method"``."""
        return {**self.policy.describe(), "method": self.method}
