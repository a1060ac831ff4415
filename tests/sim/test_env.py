"""The Gymnasium environment (sim.env): spaces, steps, rewards and the policy agent.

Also tests `sim.agent` (no test file of its own).
"""

import math
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from threadpoolctl import threadpool_info, threadpool_limits

from palpate.explore import ConfigurationError, WorkspaceError
from palpate.explore.episode import Episode, run_episode
from palpate.explore.errors import RigError
from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.gp import GPParams
from palpate.explore.method.policies import ProposedPolicy, RandomPolicy
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.views.pictures import BAR_PX, HEADER_PX
from palpate.sim import SensorParams, SimRig
from palpate.sim.agent import PolicyAgent, run_policy
from palpate.sim.env import (  # importing it registers the environment
    ENV_ID,
    LEARNING_REFIT_EVERY,
    LEARNING_SENSOR,
    LEARNING_SETTINGS,
    ActionError,
    EmbeddedBeadsEnv,
    EnvStateError,
    register_env,
)
from palpate.sim.plate import BeadConfiguration

# Same 35.2 mm field as the default sensor, a fifth of the pixels.
SENSOR = SensorParams(image_px=128, mm_per_px=0.275, contact_px=64)
FAST = EpisodeSettings(metric_step_mm=1.0)
SMALL = Budget(prior=3, exploration=2, mapping=2)
VIRIDIS_HIGH = (253, 231, 37)  # RGB of cv2.COLORMAP_VIRIDIS at 255


def make(**kw):
    """The paper's env at small sizes: its steps are `run_episode`'s (the learning defaults
    are tested on their own below)."""
    options = {
        "budget": SMALL,
        "sensor": SENSOR,
        "settings": FAST,
        "deformation_px": 32,
        "paper": True,
    }
    return gymnasium.make(ENV_ID, **(options | kw))


def random_actions(n, seed=0):
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 2))


def play(env, actions):
    rewards, infos = [], []
    for action in actions:
        _, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        infos.append(info)
        assert not truncated
        if terminated:
            break
    return np.array(rewards), infos


def test_check_env_passes_without_warnings():
    env = make()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_default_sizes_are_the_documented_ones():
    space = EmbeddedBeadsEnv().observation_space  # nothing is built before reset
    assert space["deformation"].shape == (64, 64)
    assert space["probability"].shape == space["variance"].shape == (37, 121)
    assert space["variance"].high.max() == 20.0**2
    assert space["presses"].n == Budget().total + 1
    assert EmbeddedBeadsEnv().action_space.shape == (2,)


def test_first_observation_is_the_prior():
    env = make()
    obs, info = env.reset(seed=3)
    assert obs in env.observation_space
    np.testing.assert_array_equal(obs["probability"], 0.5)
    np.testing.assert_array_equal(obs["variance"], 15.0**2)  # theta2^2 of the unfitted GP
    np.testing.assert_array_equal(obs["deformation"], 0.0)
    assert obs["presses"] == 0
    assert info["seed"] == 3 and info["next_phase"] == "prior"
    assert info["metrics"]["ce_clusters"] == pytest.approx(math.log(2.0), abs=1e-15)


def test_same_seed_same_episode_and_different_seed_differs():
    actions = random_actions(SMALL.total)
    runs = []
    for seed in (11, 11, 12):
        env = make()
        _, info = env.reset(seed=seed)
        rewards, infos = play(env, actions)
        runs.append((info["configuration"], rewards, infos[-1]["metrics"]))
        env.close()
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert runs[0][2] == runs[1][2]
    assert runs[0][0] != runs[2][0]


def test_unseeded_resets_continue_the_seeded_stream():
    seen = []
    for _ in range(2):
        env = make()
        env.reset(seed=5)
        seen.append([env.reset()[1]["configuration"] for _ in range(2)])
        seen[-1].append(env.unwrapped.episode_seed)
    assert seen[0] == seen[1]
    assert seen[0][0] != seen[0][1]


def test_configuration_option_overrides_the_draw(tmp_path):
    configuration = BeadConfiguration.from_holes([(2, 3), (2, 4), (7, 30)])
    path = configuration.write(tmp_path / "three.txt")
    env = make()
    for given in (configuration, path, str(path)):
        _, info = env.reset(seed=9, options={"configuration": given})
        assert env.unwrapped.rig.configuration == configuration
        assert env.unwrapped.rig.seed == 9 and info["beads"] == 3
    fixed = make(configuration=path)
    assert fixed.reset(seed=1)[1]["beads"] == fixed.reset()[1]["beads"] == 3


def test_a_new_seed_on_the_same_plate_keeps_the_sensor_and_presses_like_a_new_rig():
    plate = {"configuration": BeadConfiguration.from_holes([(2, 3), (2, 4), (7, 30)])}
    env = make()
    env.reset(seed=3, options=plate)
    device = env.unwrapped.rig.device
    first = env.unwrapped.rig
    env.reset(seed=4, options=plate)
    rig = env.unwrapped.rig
    assert rig.device is device and rig.seed == 4
    with SimRig(rig.configuration, seed=4, sensor=SENSOR) as own:
        np.testing.assert_array_equal(rig.press(20.0, 30.0).depth, own.press(20.0, 30.0).depth)
    with pytest.raises(RigError):
        first.press(20.0, 30.0)  # the old rig is gone, though its sensor lives on
    env.reset(seed=4, options={"configuration": BeadConfiguration.from_holes([(1, 1)])})
    assert env.unwrapped.rig.device is not device
    env.close()
    with pytest.raises(RigError):
        rig.press(20.0, 30.0)


def test_reset_options_and_files_are_checked(tmp_path):
    env = make()
    with pytest.raises(ConfigurationError, match="unknown reset option"):
        env.reset(options={"configurations": "x"})
    with pytest.raises(ConfigurationError, match=r"missing\.txt"):
        env.reset(options={"configuration": tmp_path / "missing.txt"})
    bad = tmp_path / "bad.txt"
    bad.write_text("o.x\n")
    with pytest.raises(ConfigurationError, match=r"bad\.txt:1"):
        env.reset(options={"configuration": bad})
    with pytest.raises(ConfigurationError, match="configuration"):
        env.reset(options={"configuration": 42})
    for seed in (-1, 1.5, True):
        with pytest.raises(ConfigurationError, match="seed"):
            env.reset(seed=seed)


@pytest.mark.parametrize(
    "action",
    [
        [math.nan, 0.0],
        [0.0, math.inf],
        [1.5, 0.0],
        [0.0, -1.0001],
        [0.1, 0.2, 0.3],
        [[0.1, 0.2]],
        ["a", "b"],
        [0.5 + 1j, 0.0],
        [True, False],
    ],
)
def test_bad_actions_are_rejected_and_nothing_is_pressed(action):
    env = make()
    env.reset(seed=0)
    with pytest.raises(ActionError, match="action") as caught:
        env.step(np.array(action, dtype=object) if isinstance(action[0], str) else action)
    assert isinstance(caught.value, ValueError) and isinstance(caught.value, WorkspaceError)
    assert env.unwrapped.episode.presses == []
    _, _, _, _, info = env.step(np.array([1.0, -1.0]))  # the box's corners are valid
    assert info["press_mm"] == (300.0, 0.0)


def test_rewards_sum_to_the_cross_entropy_drop():
    actions = random_actions(SMALL.total, seed=4)
    for mask in ("clusters", "beads"):
        env = make(mask=mask)
        _, start = env.reset(seed=2)
        rewards, infos = play(env, actions)
        assert start["metrics"][f"ce_{mask}"] == pytest.approx(math.log(2.0), abs=1e-15)
        final = infos[-1]["metrics"][f"ce_{mask}"]
        assert rewards.sum() == pytest.approx(math.log(2.0) - final, abs=1e-12)


def test_travel_cost_charges_each_leg():
    actions = random_actions(SMALL.total, seed=6)
    free, charged = make(), make(travel_cost_per_mm=0.01)
    free.reset(seed=2)
    charged.reset(seed=2)
    plain, infos = play(free, actions)
    costly, _ = play(charged, actions)
    presses = np.array([info["press_mm"] for info in infos])
    legs = np.concatenate([[0.0], np.hypot(*np.diff(presses, axis=0).T)])
    np.testing.assert_allclose(plain - costly, 0.01 * legs, rtol=1e-12, atol=1e-15)
    assert infos[-1]["metrics"]["travel_mm"] == pytest.approx(legs.sum())


def test_episode_ends_at_the_budget():
    env = EmbeddedBeadsEnv(budget=SMALL, sensor=SENSOR, settings=FAST)
    with pytest.raises(EnvStateError, match="reset"):
        env.step(np.zeros(2))
    obs, _ = env.reset(seed=1)
    phases, done = [], False
    while not done:
        obs, _, done, _, info = env.step(np.zeros(2) + 0.1 * len(phases))
        phases.append(info["phase"])
        assert obs["presses"] == len(phases)
    assert phases == ["prior"] * 3 + ["exploration"] * 2 + ["mapping"] * 2
    assert info["next_phase"] is None and env.unwrapped.planning_state is None
    with pytest.raises(EnvStateError, match="budget"):
        env.step(np.zeros(2))
    env.close()
    env.close()  # closing twice is allowed
    assert env.reset(seed=1)[0]["presses"] == 0  # and so is a reset after close


@pytest.mark.parametrize("policy", [ProposedPolicy, RandomPolicy])
def test_policy_agent_matches_run_episode(policy):
    budget = Budget(prior=4, exploration=4, mapping=4)
    env = make(budget=budget)
    rollout = run_policy(env, policy(), seed=7)
    configuration = env.unwrapped.rig.configuration
    rig = SimRig(configuration, seed=7, sensor=SENSOR)
    result = run_episode(rig, policy(), seed=7, budget=budget, settings=FAST)
    # Grid points near x_min are not all images of a float action: a few 1e-14 mm apart.
    np.testing.assert_allclose(rollout.presses, result.presses, rtol=0, atol=1e-9)
    assert rollout.phases == tuple(s.phase for s in result.steps)
    ce = np.concatenate([[math.log(2.0)], result.series("ce_clusters")])
    np.testing.assert_allclose(rollout.rewards, -np.diff(ce), rtol=0, atol=1e-9)
    assert rollout.total_reward == pytest.approx(math.log(2.0) - ce[-1], abs=1e-9)


def test_the_env_and_run_episode_take_the_same_step(monkeypatch):
    """Both drive `Episode.press`: the same calls, and the env's reward is that step's CE."""
    calls = {"env": [], "episode": []}
    press = Episode.press
    who = ["env"]

    def spy(self, rig, x, y, timing=None, **options):
        step = press(self, rig, x, y, timing, **options)
        calls[who[0]].append((x, y, step.record.metrics["ce_clusters"]))
        return step

    monkeypatch.setattr(Episode, "press", spy)
    budget = Budget(prior=3, exploration=2, mapping=1)
    env = make(budget=budget)
    rollout = run_policy(env, ProposedPolicy(), seed=4)
    who[0] = "episode"
    rig = SimRig(env.unwrapped.rig.configuration, seed=4, sensor=SENSOR)
    run_episode(rig, ProposedPolicy(), seed=4, budget=budget, settings=FAST)
    assert len(calls["env"]) == len(calls["episode"]) == budget.total
    np.testing.assert_allclose(calls["env"], calls["episode"], rtol=0, atol=1e-9)
    ce = [math.log(2.0)] + [c for _, _, c in calls["env"]]
    np.testing.assert_allclose(rollout.rewards, -np.diff(ce), rtol=0, atol=1e-12)


def blas_threads():
    return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")


@pytest.mark.parametrize("limit", [1, None])
def test_steps_run_with_the_settings_blas_threads(limit):
    env = make(settings=EpisodeSettings(metric_step_mm=1.0, blas_threads=limit))
    env.reset(seed=0)
    rig, seen = env.unwrapped.rig, []
    press = rig.press

    def spy(x, y):
        seen.append(blas_threads())
        return press(x, y)

    rig.press = spy
    with threadpool_limits(limits=2, user_api="blas"):
        outer = blas_threads()  # 2, or 1 on a one-core machine
        env.step(np.zeros(2))
    assert seen == [outer if limit is None else 1]


def test_policy_agent_needs_the_palpate_env():
    with pytest.raises(ConfigurationError, match="EmbeddedBeadsEnv"):
        PolicyAgent(RandomPolicy()).begin(gymnasium.make("CartPole-v1"))


def test_observation_follows_the_classifier_and_the_sensor():
    env = make()
    env.reset(seed=8)
    configuration = env.unwrapped.rig.configuration
    x, y = configuration.centres_mm()[0]  # a press on a bead
    for action in (random_actions(2, seed=1)[0], env.unwrapped.action_for(x, y)):
        obs, *_ = env.step(action)
    base = env.unwrapped
    grid = base.episode.candidates.grid
    _, var = base.episode.gp.latent(grid.points())  # the pointwise path, not latent_grid
    probability = base.episode.gp.proba(grid.points())
    np.testing.assert_allclose(obs["probability"], probability.reshape(grid.shape), atol=1e-6)
    np.testing.assert_allclose(obs["variance"], var.reshape(grid.shape), rtol=1e-6, atol=1e-4)
    touch = SimRig(configuration, seed=8, sensor=SENSOR).press(x, y)
    full = np.where(touch.valid, np.abs(touch.depth - touch.reference), 0.0)
    blocks = full.reshape(32, 4, 32, 4).mean(axis=(1, 3))
    np.testing.assert_allclose(obs["deformation"], blocks, rtol=1e-5, atol=1e-6)
    assert obs["deformation"].max() > 1.55  # the bead shows
    np.testing.assert_array_equal(obs["position"], env.unwrapped.action_for(x, y))


def test_render_modes():
    configuration = BeadConfiguration.from_holes([(0, 0), (0, 1)])  # near y = 0, x = 0
    pictures = {}
    for mode in ("rgb_array", "depth_array"):
        env = make(render_mode=mode, configuration=configuration)
        env.reset(seed=0)
        env.step(env.unwrapped.action_for(9.75, 6.95))
        pictures[mode] = env.render()
    grid = env.unwrapped.episode.grid
    ny, nx = grid.shape
    rgb = pictures["rgb_array"]
    top = HEADER_PX  # the title and the panels' names above, a colour bar under each map
    assert rgb.dtype == np.uint8 and rgb.shape == (top + ny + BAR_PX, 3 * nx + 8, 3)
    header = rgb[:top]
    assert (header < 128).any() and (header[:, 2 * nx + 8 :] < 128).any()  # text over each
    bar = rgb[top + ny, :nx].astype(int)  # probability's bar: viridis from 0 to 1
    assert np.abs(bar[-1] - np.array(VIRIDIS_HIGH)).sum() < 30 and bar[0, 2] > bar[0, 1]
    truth_panel = rgb[top : top + ny, 2 * nx + 8 :]
    bead = np.all(truth_panel == VIRIDIS_HIGH, axis=-1)
    mask = env.unwrapped.episode.truth.clusters
    np.testing.assert_array_equal(bead, np.flipud(mask))  # +y up: the beads sit at the bottom
    assert bead[ny - 1 - 7, 10] and not bead[0, 10]
    touch = SimRig(configuration, seed=0, sensor=SENSOR).press(9.75, 6.95)
    depth = pictures["depth_array"]
    assert depth.dtype == np.float32 and depth.shape == (128, 128)
    np.testing.assert_array_equal(depth, touch.depth)


def test_depth_array_shows_the_gel_at_rest_before_the_first_press():
    env = make(render_mode="depth_array", configuration=BeadConfiguration.from_holes([(0, 0)]))
    env.reset(seed=0)
    rest = env.render()
    # The undeformed dome, R - sqrt(R^2 - r^2) from its tip, R = 17 mm beyond its rim.
    n, mm_per_px, radius = SENSOR.image_px, SENSOR.mm_per_px, SENSOR.dome_radius_mm
    centre = (np.arange(n) - (n - 1) / 2) * mm_per_px
    r = np.minimum(np.hypot(*np.meshgrid(centre, centre)), radius)
    np.testing.assert_allclose(rest, radius - np.sqrt(radius**2 - r**2), atol=2e-3)
    assert rest.min() < 0.01 and rest.max() == pytest.approx(radius)
    obs, *_ = env.step(env.unwrapped.action_for(9.75, 6.95))  # a press on the bead
    pressed = env.render()
    gel = np.where(np.hypot(*np.meshgrid(centre, centre)) <= radius, np.abs(pressed - rest), 0.0)
    blocks = gel.reshape(32, 4, 32, 4).mean(axis=(1, 3))  # the observation's area average
    np.testing.assert_allclose(obs["deformation"], blocks, rtol=1e-5, atol=1e-6)
    assert obs["deformation"].max() > 1.0  # the bead shows in the depth, against the rest
    env.reset(seed=1)
    np.testing.assert_array_equal(env.render(), rest)  # a new episode starts at rest again


def test_make_takes_mappings_and_checks_parameters():
    env = gymnasium.make(
        ENV_ID,
        budget={"prior": 1, "exploration": 0, "mapping": 1},
        sensor={"image_px": 128, "mm_per_px": 0.275, "contact_px": 64},
        settings={"metric_step_mm": 1.0},
        generator={"clusters": 1, "beads_mean": 5.0},
    )
    _, info = env.reset(seed=0)
    assert env.observation_space["presses"].n == 3
    assert env.unwrapped.rig.sensor.image_px == 128 and 1 <= info["beads"] <= 12
    bad = [
        {"budget": {"priors": 1}},
        {"sensor": {"image_px": 0}},
        {"sensor": 3},
        {"generator": {"colour": 1}},
        {"mask": "hull"},
        {"travel_cost_per_mm": -1.0},
        {"travel_cost_per_mm": math.nan},
        {"deformation_px": 4096},
    ]
    for kwargs in bad:
        with pytest.raises(ConfigurationError):
            gymnasium.make(ENV_ID, **kwargs)
    for mode in ("ansi", "rgb"):
        with pytest.raises(ConfigurationError, match="render_mode"):
            EmbeddedBeadsEnv(render_mode=mode)


def test_registration_happens_once():
    assert gymnasium.spec(ENV_ID).entry_point == "palpate.sim.env:EmbeddedBeadsEnv"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        register_env()
        register_env()
    assert caught == []


def test_action_for_inverts_the_action_mapping():
    env = EmbeddedBeadsEnv()
    for x, y in [(0.0, 0.0), (300.0, 90.4), (123.456, 45.678), (2.5, 87.5)]:
        action = env.action_for(x, y)
        back = env.workspace.from_unit((action + 1.0) / 2.0)[0]
        np.testing.assert_allclose(back, [x, y], rtol=0, atol=1e-12)
    with pytest.raises(WorkspaceError):
        env.action_for(301.0, 0.0)


def test_the_fast_reward_is_the_cross_entropy_drop_on_the_candidate_grid():
    from palpate.explore.method.gp import probit_average
    from palpate.explore.method.metrics import cross_entropy

    env = make(reward_grid="candidates")
    _, info = env.reset(seed=3)
    base = env.unwrapped
    truth = base.rig.ground_truth(base.workspace.grid(FAST.candidate_step_mm))
    start = info["metrics"]["ce_clusters"]
    rewards = []
    for _ in range(4):
        _, reward, _, _, info = env.step(env.action_space.sample())
        rewards.append(reward)
        mean, var = base.episode.gp.latent_grid(base.episode.candidates.grid)
        expected = cross_entropy(probit_average(mean, var), truth.clusters)
        assert info["metrics"]["ce_clusters"] == pytest.approx(expected, rel=1e-12)
        assert set(info["metrics"]) == {"ce_clusters", "travel_mm", "rig_time_s"}
    assert sum(rewards) == pytest.approx(start - info["metrics"]["ce_clusters"], abs=1e-12)
    with pytest.raises(ConfigurationError, match="reward_grid"):
        EmbeddedBeadsEnv(reward_grid="coarse")


@pytest.mark.parametrize("grid", ["candidates", "metric"])
def test_the_ap_reward_is_the_rise_of_average_precision(grid):
    from sklearn.metrics import average_precision_score

    from palpate.explore.method.gp import probit_average

    env = make(reward_grid=grid, reward="average_precision")
    _, info = env.reset(seed=3)
    base = env.unwrapped
    step_mm = FAST.candidate_step_mm if grid == "candidates" else FAST.metric_step_mm
    map_grid = base.workspace.grid(step_mm)
    truth = base.rig.ground_truth(map_grid).clusters.ravel()
    start = info["metrics"]["ap_clusters"]
    assert start == pytest.approx(truth.mean(), rel=1e-12)  # the no-data map: the base rate
    rewards = []
    for action in random_actions(5, seed=4):
        _, reward, _, _, info = env.step(action)
        rewards.append(reward)
        probability = probit_average(*base.episode.gp.latent_grid(map_grid)).ravel()
        expected = average_precision_score(truth, probability)
        assert info["metrics"]["ap_clusters"] == pytest.approx(expected, rel=1e-9)
    assert sum(rewards) == pytest.approx(info["metrics"]["ap_clusters"] - start, abs=1e-12)
    assert max(rewards) > 0.0  # the presses moved the ranking


def test_the_ap_reward_is_zero_on_a_plate_without_beads():
    env = make(reward="average_precision")
    env.reset(seed=0, options={"configuration": BeadConfiguration.empty()})
    rewards, infos = play(env, random_actions(SMALL.total))
    assert np.all(rewards == 0.0) and math.isnan(infos[-1]["metrics"]["ap_clusters"])
    with pytest.raises(ConfigurationError, match="reward must be one of"):
        EmbeddedBeadsEnv(reward="iou")


def test_make_vec_steps_independent_copies():
    envs = gymnasium.make_vec(
        ENV_ID,
        num_envs=2,
        vectorization_mode="sync",
        budget=SMALL,
        sensor=SENSOR,
        settings=FAST,
        deformation_px=32,
        reward_grid="candidates",
    )
    obs, _ = envs.reset(seed=[1, 2])
    assert obs["probability"].shape == (2, 37, 121)
    for _ in range(SMALL.total):
        obs, rewards, terminated, _, _ = envs.step(envs.action_space.sample())
    assert terminated.all() and rewards.shape == (2,)
    envs.close()


def test_a_fixed_method_runs_in_the_env_only_with_its_fixes():
    spec = PolicySpec("proposed-fixed")
    with pytest.raises(ConfigurationError, match="settings the environment was not made with"):
        run_policy(make(), spec.build(), seed=5)
    budget = Budget(prior=3, exploration=2, mapping=1)
    env = make(budget=budget, settings=spec.settings(FAST))
    rollout = run_policy(env, spec.build(), seed=5)
    rig = SimRig(env.unwrapped.rig.configuration, seed=5, sensor=SENSOR)
    result = run_episode(rig, spec.build(), seed=5, budget=budget, settings=FAST)
    np.testing.assert_allclose(rollout.presses, result.presses, rtol=0, atol=1e-9)


def test_the_defaults_are_for_learning_and_the_paper_is_one_option_away():
    env = EmbeddedBeadsEnv()
    assert env.reward_grid == "candidates" and not env.paper
    assert env.settings == LEARNING_SETTINGS and env.sensor == LEARNING_SENSOR
    assert env.settings.gp.refit_every == LEARNING_REFIT_EVERY > 1
    assert env.sensor.renderer == "computed"
    # Everything but the refit cadence and the grid variance's precision is the paper's.
    assert env.settings == EpisodeSettings(
        gp=GPParams(refit_every=LEARNING_REFIT_EVERY, grid_precision="single")
    )
    assert env.sensor == SensorParams(renderer="computed")
    paper = gymnasium.make(ENV_ID, paper=True).unwrapped
    assert paper.reward_grid == "metric" and paper.paper
    assert paper.settings == EpisodeSettings() and paper.sensor == SensorParams()
    # A mapping replaces fields of the defaults in force; an instance and a grid win over both.
    assert EmbeddedBeadsEnv(settings={"metric_step_mm": 1.0}).settings.gp.refit_every == 8
    assert EmbeddedBeadsEnv(settings={"metric_step_mm": 1.0}, paper=True).settings == FAST
    small = EmbeddedBeadsEnv(sensor={"image_px": 128, "mm_per_px": 0.275, "contact_px": 64}).sensor
    assert small.renderer == "computed" and small.image_px == 128
    assert EmbeddedBeadsEnv(settings=FAST).settings.gp.refit_every == 1
    assert EmbeddedBeadsEnv(reward_grid="metric").reward_grid == "metric"
    assert EmbeddedBeadsEnv(paper=True, reward_grid="candidates").reward_grid == "candidates"
    for bad in ("yes", 1, None):
        with pytest.raises(ConfigurationError, match="paper"):
            EmbeddedBeadsEnv(paper=bad)


def test_the_default_env_refits_theta_every_kth_press_on_the_computed_relief():
    small = {"image_px": 128, "mm_per_px": 0.275, "contact_px": 64}
    budget = Budget(prior=4, exploration=4, mapping=4)
    env = EmbeddedBeadsEnv(budget=budget, sensor=small, deformation_px=32)
    env.reset(seed=6)
    assert env.rig.sensor.renderer == "computed"
    thetas = []
    for action in random_actions(budget.total, seed=3):
        env.step(action)
        thetas.append(env.episode.gp.theta)
    changed = [i for i in range(1, len(thetas)) if thetas[i] != thetas[i - 1]]
    # Fitted at the first press and at every LEARNING_REFIT_EVERY-th after it, nowhere else.
    assert set(changed) <= set(range(0, budget.total, LEARNING_REFIT_EVERY))
    assert thetas[0] != GPParams().theta
    # The same steps as run_episode with the same settings and sensor.
    rollout = run_policy(env, RandomPolicy(), seed=6)
    rig = SimRig(env.rig.configuration, seed=6, sensor=env.sensor)
    result = run_episode(rig, RandomPolicy(), seed=6, budget=budget, settings=env.settings)
    np.testing.assert_allclose(rollout.presses, result.presses, rtol=0, atol=1e-9)
    assert env.episode.gp.theta == result.steps[-1].theta
