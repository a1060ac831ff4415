import numpy as np
import pytest
from scipy import ndimage

from palpate.explore import ConfigurationError
from palpate.sim.families import (
    EIGHTH_HELDOUT_SEED,
    FAMILIES,
    FIFTH_HELDOUT_SEED,
    FIRST_FAMILIES,
    FOURTH_HELDOUT_SEED,
    HELDOUT_SEED,
    NEW_HELDOUT_SEED,
    NINTH_HELDOUT_SEED,
    SEVENTH_HELDOUT_SEED,
    SIXTH_HELDOUT_SEED,
    THIRD_HELDOUT_SEED,
    eighth_heldout_set,
    family_set,
    fifth_heldout_set,
    fourth_heldout_set,
    generate_family,
    lone_heavy_set,
    new_heldout_set,
    ninth_heldout_set,
    seventh_heldout_set,
    sixth_heldout_set,
    third_heldout_set,
)


def _components(configuration):
    """Sizes of the 4-connected groups of beads, by scipy (not `BeadConfiguration.groups`)."""
    labels, count = ndimage.label(configuration.occupied)
    return sorted(int(np.sum(labels == k)) for k in range(1, count + 1))


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_family_is_reproducible_and_fits_the_plate(family):
    a = generate_family(family, np.random.default_rng([5, 1]))
    b = generate_family(family, np.random.default_rng([5, 1]))
    assert a == b and a.shape == (10, 34)


def test_families_have_their_shapes():
    rng = np.random.default_rng(11)
    assert generate_family("empty", rng).count == 0
    assert generate_family("single", rng).count == 1
    sparse = generate_family("sparse", rng)
    assert 3 <= sparse.count <= 8 and sparse.groups() == sparse.count  # all apart
    dense = generate_family("dense", rng)
    assert dense.count >= 12 and dense.groups() <= 2
    letters = generate_family("letters", rng)
    assert letters.count >= 2 * 9  # at least two 5 x 5 capitals of 9 beads or more


def test_the_held_out_set_is_fixed_by_its_seed():
    heldout = family_set(HELDOUT_SEED, 2)
    # Two of every first family but the empty one, which has a single plate.
    assert len(heldout) == 2 * len(FIRST_FAMILIES) - 1 and "rings-1" in heldout
    assert "empty-0" in heldout and "empty-1" not in heldout
    again = family_set(HELDOUT_SEED, 2)
    assert all(heldout[name] == again[name] for name in heldout)
    other = family_set(HELDOUT_SEED + 1, 2)
    assert any(heldout[name] != other[name] for name in heldout)
    assert set(family_set(0, 1, ("rings", "empty"))) == {"rings-0", "empty-0"}


def test_an_unknown_family_is_a_configuration_error():
    with pytest.raises(ConfigurationError, match="unknown configuration family 'blobs'"):
        generate_family("blobs", 0)


@pytest.mark.parametrize("seed", range(12))
def test_the_new_families_have_their_shapes(seed):
    rng = np.random.default_rng([seed, 99])
    shapes = _components(generate_family("polyomino", rng))
    assert 1 <= len(shapes) <= 3 and all(1 <= n <= 40 for n in shapes)
    pairs = _components(generate_family("pairs", rng))
    assert 2 <= len(pairs) <= 6 and set(pairs) == {2}
    mixture = _components(generate_family("mixture", rng))
    assert 15 <= mixture[-1] <= 40 and 2 <= len(mixture) - 1 <= 6 and set(mixture[:-1]) == {1}


def test_polyominoes_come_in_every_size():
    sizes = {
        n
        for seed in range(60)
        for n in _components(generate_family("polyomino", np.random.default_rng([seed, 3])))
    }
    assert min(sizes) == 1 and max(sizes) >= 38  # from one hole to about 40


# sha256 of the names and plate texts of the sets drawn before the new families came, so that
# adding families cannot change a set already used (the tuning plates, the first held-out set)
FIRST_SETS = {HELDOUT_SEED: "905f1abb2fd953d9", 1: "7c08b9bccf2fa7c5"}


@pytest.mark.parametrize("seed", sorted(FIRST_SETS))
def test_the_sets_drawn_before_the_new_families_are_unchanged(seed):
    import hashlib

    drawn = family_set(seed, 2)
    text = "".join(f"{name}\n{c.to_text()}" for name, c in drawn.items())
    assert hashlib.sha256(text.encode()).hexdigest()[:16] == FIRST_SETS[seed]
    assert all(name.rsplit("-", 1)[0] in FIRST_FAMILIES for name in drawn)


def test_the_new_held_out_set_has_every_family_and_its_own_seed():
    assert NEW_HELDOUT_SEED != HELDOUT_SEED
    fresh = new_heldout_set(2)
    assert {name.rsplit("-", 1)[0] for name in fresh} == set(FAMILIES)
    assert len(fresh) == 2 * len(FAMILIES) - 1
    assert all(fresh[name] == c for name, c in new_heldout_set(2).items())
    old = family_set(HELDOUT_SEED, 2)
    assert not any(fresh[name] == old[name] for name in old if not name.startswith("empty"))


def test_a_lone_heavy_set_has_more_single_and_sparse_plates_drawn_as_family_set_draws_them():
    drawn = lone_heavy_set(1, per_family=2, lone_per_family=5)
    families = [name.rsplit("-", 1)[0] for name in drawn]
    assert families.count("single") == 5 and families.count("sparse") == 5
    assert families.count("rings") == 2 and families.count("empty") == 1
    assert set(families) == set(FAMILIES)
    dev = family_set(1, 5, ("single", "sparse")) | family_set(1, 2, ("rings",))
    assert all(drawn[name] == c for name, c in dev.items())


def test_the_third_held_out_set_is_its_own_seeds():
    assert THIRD_HELDOUT_SEED not in (HELDOUT_SEED, NEW_HELDOUT_SEED, 1, 2)
    third = third_heldout_set()
    assert list(third) == list(lone_heavy_set(THIRD_HELDOUT_SEED))
    assert all(third[name] == c for name, c in lone_heavy_set(THIRD_HELDOUT_SEED).items())


def test_the_fourth_held_out_set_is_its_own_seed_in_the_third_sets_make_up():
    assert FOURTH_HELDOUT_SEED not in (HELDOUT_SEED, NEW_HELDOUT_SEED, THIRD_HELDOUT_SEED, 1, 2)
    fourth = fourth_heldout_set()
    families = [name.rpartition("-")[0] for name in fourth]
    assert families.count("single") == 4 and families.count("sparse") == 4
    assert set(families) == set(FAMILIES) and len(fourth) == len(FAMILIES) + 6
    assert all(fourth[name] == c for name, c in lone_heavy_set(FOURTH_HELDOUT_SEED, 1, 4).items())
    third = third_heldout_set(1, 4)
    assert any(fourth[name] != third[name] for name in fourth if name != "empty-0")


def test_the_fifth_held_out_set_is_a_new_seed_with_three_times_the_fourths_plates():
    seen = (HELDOUT_SEED, NEW_HELDOUT_SEED, THIRD_HELDOUT_SEED, FOURTH_HELDOUT_SEED, 1, 2, 7, 1729)
    assert FIFTH_HELDOUT_SEED not in seen
    fifth = fifth_heldout_set()
    families = [name.rpartition("-")[0] for name in fifth]
    assert families.count("single") == 12 and families.count("sparse") == 12
    others = [f for f in FAMILIES if f not in ("single", "sparse", "empty")]
    assert all(families.count(f) == 3 for f in others) and len(fifth) == 48 + 1  # one empty
    fourth = fourth_heldout_set()
    assert all(fifth[name] != fourth[name] for name in fourth if not name.startswith("empty"))


def test_the_sixth_held_out_set_is_a_new_seed_in_the_fifth_sets_make_up():
    seen = (HELDOUT_SEED, NEW_HELDOUT_SEED, THIRD_HELDOUT_SEED, FOURTH_HELDOUT_SEED)
    assert SIXTH_HELDOUT_SEED not in (*seen, FIFTH_HELDOUT_SEED, 1, 2, 7, 1729)
    sixth, fifth = sixth_heldout_set(), fifth_heldout_set()
    assert list(sixth) == list(fifth)  # the same families and counts, in the same order
    assert all(sixth[name] == c for name, c in lone_heavy_set(SIXTH_HELDOUT_SEED, 3, 12).items())
    assert all(sixth[name] != fifth[name] for name in fifth if not name.startswith("empty"))


# The sets drawn in the fifth set's make-up after it, in the order they were drawn.
LATER_SETS = [
    (SIXTH_HELDOUT_SEED, sixth_heldout_set),
    (SEVENTH_HELDOUT_SEED, seventh_heldout_set),
    (EIGHTH_HELDOUT_SEED, eighth_heldout_set),
    (NINTH_HELDOUT_SEED, ninth_heldout_set),
]


@pytest.mark.parametrize("k", range(1, len(LATER_SETS)), ids=["seventh", "eighth", "ninth"])
def test_each_later_held_out_set_is_a_new_seed_in_the_fifth_sets_make_up(k):
    seen = (HELDOUT_SEED, NEW_HELDOUT_SEED, THIRD_HELDOUT_SEED, FOURTH_HELDOUT_SEED)
    seen += (FIFTH_HELDOUT_SEED, *(seed for seed, _ in LATER_SETS[:k]), 1, 2, 7, 1729)
    seed, draw = LATER_SETS[k]
    assert seed not in seen
    new, before = draw(), LATER_SETS[k - 1][1]()
    assert list(new) == list(before)  # the same families and counts, in the same order
    assert all(new[name] != before[name] for name in before if not name.startswith("empty"))
