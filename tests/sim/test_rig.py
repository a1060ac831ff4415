import json

import numpy as np
import pytest

from palpate.explore import ConfigurationError, Rig, RigError, Workspace, WorkspaceError
from palpate.explore.episode import run_episode
from palpate.explore.method.policies import ProposedPolicy
from palpate.explore.method.settings import Budget
from palpate.sim import BeadConfiguration, SensorParams, SimRig, generate
from palpate.sim.plate import bundled_configurations
from palpate.sim.rig import configuration_key, press_generator

CONFIG = generate(12)


@pytest.fixture(scope="module")
def rig():
    with SimRig(CONFIG, seed=3) as rig:
        yield rig


def test_simrig_is_a_rig_over_the_plate(rig):
    assert isinstance(rig, Rig)
    assert rig.workspace == Workspace()
    touch = rig.press(100.0, 40.0)
    assert touch.shape == (640, 640)
    assert touch.mm_per_px == pytest.approx(0.055)
    assert touch.press_depth_mm == 12.0 and touch.rotation_deg == 0.0
    assert set(touch.meta) == {"depth_pass_s", "contact_s"}
    assert all(v >= 0 for v in touch.meta.values())
    assert touch.valid.sum() > 0.7 * touch.valid.size


@pytest.mark.parametrize("point", [(-0.1, 10.0), (300.5, 10.0), (10.0, 91.0), (np.nan, 5.0)])
def test_press_outside_the_workspace_is_refused_before_anything_moves(rig, point):
    built = rig.device.depth_pass.tiles_built
    with pytest.raises(WorkspaceError):
        rig.press(*point)
    assert rig.device.depth_pass.tiles_built == built


def test_same_seed_and_position_give_a_bit_identical_touch_from_any_rig(rig):
    other = SimRig(CONFIG, seed=3)
    other.press(250.0, 80.0)  # a different history must not matter
    for x, y in [(50.5, 20.25), (123.456, 78.9)]:
        a, b = rig.press(x, y), other.press(x, y)
        np.testing.assert_array_equal(a.depth, b.depth)
        np.testing.assert_array_equal(a.reference, b.reference)
    again = rig.press(50.5, 20.25)
    np.testing.assert_array_equal(again.depth, rig.press(50.5, 20.25).depth)


def test_other_seed_other_noise_same_physics(rig):
    other = SimRig(CONFIG, seed=4, sensor=SensorParams(relief="direct"))
    a, b = rig.press(70.0, 30.0), other.press(70.0, 30.0)
    diff = np.abs(a.depth - b.depth)
    assert diff.max() > 0.1  # the noise differs
    assert np.median(diff[a.valid]) < 0.5  # the deformation does not
    key = configuration_key(CONFIG)
    assert press_generator(3, 70.0, 30.0, key).random() != (
        press_generator(3, 70.001, 30.0, key).random()
    )


def test_the_noise_is_the_plates_own_and_shared_by_everyone_pressing_it():
    empty, one = BeadConfiguration.empty(), BeadConfiguration.from_holes([(9, 33)])
    keys = {configuration_key(c) for c in (empty, one, CONFIG)}
    assert len(keys) == 3
    assert configuration_key(BeadConfiguration.from_holes([(9, 33)])) == configuration_key(one)
    # same plate, seed and position: the same draw; another plate: another draw
    same = [press_generator(32, 287.6, 22.6, configuration_key(one)).random(4) for _ in range(2)]
    np.testing.assert_array_equal(*same)
    other = press_generator(32, 287.6, 22.6, configuration_key(empty)).random(4)
    assert not np.any(other == same[0])
    # far from the one bead, the two plates' foam is the same: their touches differ by the noise
    direct = SensorParams(relief="direct")
    with SimRig(empty, seed=32, sensor=direct) as a, SimRig(one, seed=32, sensor=direct) as b:
        ta, tb = a.press(40.0, 40.0), b.press(40.0, 40.0)
        diff = np.abs(ta.depth - tb.depth)[ta.valid]
        assert diff.max() > 0.1 and np.median(diff) < 0.5
        with SimRig(one, seed=32, sensor=direct) as again:
            np.testing.assert_array_equal(again.press(40.0, 40.0).depth, tb.depth)


def test_the_configuration_key_is_a_fixed_digest_not_pythons_hash():
    # SHA-256 of the mask: the same in every process (Python's hash of bytes is salted)
    assert configuration_key(BeadConfiguration.empty()) == 0x21ED40F8887DAD10


def test_ground_truth_is_the_configurations(rig):
    grid = Workspace().grid(2.5)
    ours, theirs = rig.ground_truth(grid), CONFIG.ground_truth(grid)
    np.testing.assert_array_equal(ours.clusters, theirs.clusters)
    np.testing.assert_array_equal(ours.height, theirs.height)


def test_describe_is_json(rig):
    text = json.dumps(rig.describe())
    assert '"renderer": "rangefinder"' in text or '"renderer": "opengl"' in text
    assert BeadConfiguration.parse(rig.describe()["identity"]["configuration"]) == CONFIG


def test_rig_from_a_plate_file_and_bad_arguments(tmp_path):
    path = CONFIG.write(tmp_path / "c.txt")
    with SimRig(path, sensor=SensorParams(relief="direct")) as from_file:
        assert from_file.configuration == CONFIG
    with pytest.raises(RigError, match="closed"):
        from_file.press(10.0, 10.0)
    for seed in (-1, 1.5, True):
        with pytest.raises(ConfigurationError, match="seed"):
            SimRig(CONFIG, seed=seed)


def test_run_episode_runs_on_the_simrig_unchanged():
    config = BeadConfiguration.read(bundled_configurations()[0])
    with SimRig(config, seed=1) as rig:
        result = run_episode(
            rig, ProposedPolicy(), seed=0, budget=Budget(prior=4, exploration=2, mapping=2)
        )
    assert len(result.steps) == 8
    assert result.truth is not None
    labels = result.y.tolist()
    assert set(labels) <= {0, 1}


def test_simrig_reports_its_sensors_footprint(rig):
    from palpate.sim.params import sensor_footprint

    assert rig.footprint() == sensor_footprint(SensorParams(), 12.0)
    assert rig.footprint() is not None and "paper" in rig.footprint().source
