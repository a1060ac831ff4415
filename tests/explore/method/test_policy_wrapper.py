"""`policies.PolicyWrapper`: one base that forwards the Policy interface, and the two wrappers on it
(the catalog's named methods, the operator's `SteeredPolicy`)."""

import numpy as np

from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.policies import (
    Phase,
    Policy,
    PolicyWrapper,
    ProposedPolicy,
    RandomPolicy,
    RanksCandidates,
)
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.views.operator import SteeredPolicy
from tests.explore.method.test_policies import WS, _state

PRESSES = [(30.0, 20.0), (150.0, 45.0), (270.0, 70.0)]
X = np.array([*PRESSES, (150.0, 47.5)])
Y = np.array([0, 1, 0, 1])


def _chosen(policy, seed=0):
    policy.reset(WS, 0, np.random.default_rng(seed))
    state = _state(Phase.EXPLORATION, PRESSES, X, Y)
    return policy.choose(state), policy.ranked(state, 3) if isinstance(
        policy, RanksCandidates
    ) else None


def test_a_wrapper_chooses_ranks_and_describes_as_the_policy_it_wraps():
    inner = ProposedPolicy()
    wrapped = PolicyWrapper(PolicyWrapper(ProposedPolicy()))
    assert isinstance(wrapped, Policy) and isinstance(wrapped, RanksCandidates)
    assert _chosen(wrapped) == _chosen(inner)
    assert wrapped.describe() == inner.describe() and wrapped.name == inner.name
    assert isinstance(wrapped.unwrapped, ProposedPolicy)


def test_a_wrapper_of_a_policy_that_does_not_rank_offers_no_ranking():
    wrapped = PolicyWrapper(RandomPolicy())
    choice, ranked = _chosen(wrapped, seed=3)
    assert ranked == [] and choice == _chosen(RandomPolicy(), seed=3)[0]


def test_named_methods_and_steered_policies_are_wrappers(tmp_path):
    named = PolicySpec("proposed-lse").build()
    assert isinstance(named, PolicyWrapper) and named.describe()["method"] == "proposed-lse"
    steered = SteeredPolicy(named, None, RunDirectory(tmp_path / "run"))
    assert steered.unwrapped is named.policy and steered.describe() == named.describe()
    assert steered.name == named.name
