"""Perturbed episodes: the draws, the robust score, and their use in the curriculum; utility options."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_curriculum as mc
from mjx_curriculum import robust

ROBUST = dict(episodes=3, height_noise=0.03, friction_noise=0.1, force_noise=0.3)


@pytest.fixture(scope="module")
def knots():
    # Large enough that the actuators saturate: the force limit then changes the motion.
    return jax.random.normal(jax.random.PRNGKey(5), (4, 20, 6)) * 1.5


@pytest.fixture(scope="module", params=["native", "mjx"])
def robust_fitness(request, short_cheetah):
    fitness = mc.make_fitness(short_cheetah, 20, request.param, **ROBUST)
    return fitness, jax.jit(fitness.episode_metrics)


def test_episodes_are_deterministic_per_key(robust_fitness, knots):
    fitness, episodes = robust_fitness
    a = episodes(knots, 0.2, jax.random.PRNGKey(1))
    b = episodes(knots, 0.2, jax.random.PRNGKey(1))
    c = episodes(knots, 0.2, jax.random.PRNGKey(2))
    np.testing.assert_array_equal(a.utility, b.utility)
    np.testing.assert_array_equal(a.envs.box_height, b.envs.box_height)
    assert not np.allclose(a.envs.force_scale, c.envs.force_scale)
    assert a.utility.shape == (3, 4) and a.score.shape == (4,) and a.success_rate.shape == (4,)
    # The perturbations are the documented ranges around the nominal environment.
    assert np.all(np.abs(np.asarray(a.envs.box_height) - 0.2) <= 0.03 + 1e-6)
    assert np.all(np.abs(np.asarray(a.envs.friction_scale) - 1.0) <= 0.1 + 1e-6)
    assert np.all(np.abs(np.asarray(a.envs.force_scale) - 1.0) <= 0.3 + 1e-6)
    # The episodes differ from each other (the force limit matters to saturated actuators).
    assert np.ptp(np.asarray(a.utility), axis=0).max() > 1e-3
    # The call form returns the robust score of the same draw.
    np.testing.assert_array_equal(jax.jit(fitness.__call__)(knots, 0.2, jax.random.PRNGKey(1)), a.score)


def test_each_episode_is_the_nominal_fitness_in_its_environment(robust_fitness, knots):
    fitness, episodes = robust_fitness
    em = episodes(knots, 0.2, jax.random.PRNGKey(3))
    nominal = jax.jit(mc.make_fitness(fitness.task, 20, fitness.backend).__call__)  # one compile
    for r in range(3):
        env = mc.EnvParams(
            *(float(getattr(em.envs, f)[r]) for f in ("box_height", "friction_scale", "force_scale"))
        )
        np.testing.assert_allclose(em.utility[r], nominal(knots, env), rtol=1e-4)


def test_one_noiseless_episode_is_the_nominal_fitness(short_cheetah, knots):
    nominal = mc.make_fitness(short_cheetah, 20, "native")
    one = mc.make_fitness(short_cheetah, 20, "native", episodes=1)
    assert robust.is_nominal(one.options)
    np.testing.assert_array_equal(one(knots, 0.1, jax.random.PRNGKey(9)), nominal(knots, 0.1))
    np.testing.assert_array_equal(one.episode_metrics(knots, 0.1).utility[0], nominal(knots, 0.1))


def test_robust_score_never_holds_nan(short_cheetah, knots):
    # NaN and inf knots diverge; huge finite knots are clipped to the control range and run.
    bad = knots.at[0].set(jnp.nan).at[1, 3, 2].set(jnp.inf).at[2].multiply(1e30)
    for score in ("mean", "quantile"):
        fitness = mc.make_fitness(short_cheetah, 20, "native", **ROBUST, robust_score=score)
        em = fitness.episode_metrics(bad, 0.1, jax.random.PRNGKey(0))
        assert np.all(np.isfinite(em.score)) and np.all(np.isfinite(em.utility))
        np.testing.assert_allclose(em.score[:2], mc.DIVERGED_UTILITY, rtol=1e-6)
        assert np.all(em.score[2:] > -1e4 * 21) and np.all(em.diverged[:, :2])
        assert np.all(em.success_rate[:2] == 0.0)


def test_aggregate_is_the_mean_or_an_observed_lower_quantile():
    u = jnp.array([[-1.0, -5.0], [-2.0, -1e10], [-3.0, -4.0], [-4.0, -6.0]])
    mean = mc.FitnessOptions(episodes=4)
    np.testing.assert_allclose(robust.aggregate(u, mean), [-2.5, np.mean([-5.0, -1e10, -4.0, -6.0])])
    # Sorted, the quantile 0.5 of 4 lies between the 2nd and 3rd value: "lower" takes the 2nd.
    q = mc.FitnessOptions(episodes=4, robust_score="quantile", robust_quantile=0.5)
    np.testing.assert_array_equal(robust.aggregate(u, q), [-3.0, -6.0])  # observed values, no blend
    worst = mc.FitnessOptions(episodes=4, robust_score="quantile", robust_quantile=0.0)
    np.testing.assert_array_equal(robust.aggregate(u, worst), [-4.0, -1e10])


def test_gate_ranks_every_nominal_failure_below_every_pass():
    score = jnp.array([-40.0, -60.0, -20.0, -1e10])
    nominal = jnp.array([-10.0, -30.0, -15.0, -25.0])
    passed = jnp.array([False, True, False, True])
    gated = np.asarray(robust.gate(score, nominal, passed))
    np.testing.assert_allclose(gated, [-10.0 + robust.GATE_OFFSET, -60.0, -15.0 + robust.GATE_OFFSET, -1e10])
    # The pass ranks first although two failures have the better nominal and robust scores; the
    # failures keep their nominal order; a pass whose episode diverged ranks last.
    assert list(np.argsort(-gated)) == [1, 0, 2, 3]


@pytest.mark.parametrize("backend", ["native", "mjx"])
def test_gated_score_is_the_robust_score_of_nominal_passes(short_cheetah, knots, backend):
    # A test these knots can pass on flat ground: the torso's farthest distance from the goal over the
    # end window (the whole short episode) decides it, 2.62 to 2.75 m for these four members.
    task = dataclasses.replace(
        short_cheetah,
        success_radius=2.66,
        clearance=-100.0,
        upright_angle=np.pi,
        max_tilt=np.pi,
        settle_speed=1e3,
    )
    plain = mc.make_fitness(task, 20, backend, **ROBUST)
    gated = mc.make_fitness(task, 20, backend, **ROBUST, robust_gate=True)
    nominal = jax.jit(mc.make_fitness(task, 20, backend).metrics)(knots, 0.0)
    key = jax.random.PRNGKey(4)
    a = jax.jit(plain.episode_metrics)(knots, 0.0, key)
    b = jax.jit(gated.episode_metrics)(knots, 0.0, key)
    assert a.nominal_utility is None and b.nominal_utility.shape == (4,)
    # The perturbed episodes are the ungated ones; the extra episode is the nominal one.
    np.testing.assert_array_equal(a.envs.box_height, b.envs.box_height)
    np.testing.assert_allclose(b.utility, a.utility, rtol=1e-6)
    np.testing.assert_allclose(b.nominal_utility, nominal.utility, rtol=1e-6)
    np.testing.assert_array_equal(b.nominal_success, nominal.success)
    passed = np.asarray(nominal.success)
    assert 0 < passed.sum() < 4, passed  # both branches of the gate are exercised
    expected = np.where(passed, a.score, np.asarray(nominal.utility) + robust.GATE_OFFSET)
    np.testing.assert_allclose(b.score, expected, rtol=1e-6)
    np.testing.assert_allclose(jax.jit(gated.__call__)(knots, 0.0, key), b.score, rtol=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(robust_gate=True), "robust_gate needs perturbed episodes"),
        (dict(episodes=2, robust_gate="yes"), "robust_gate"),
        (dict(episodes=0), "episodes"),
        (dict(episodes=2.5), "episodes"),
        (dict(height_noise=-0.1), "height_noise"),
        (dict(friction_noise=1.0), "friction_noise"),
        (dict(force_noise=float("nan")), "force_noise"),
        (dict(robust_score="median"), "robust_score"),
        (dict(robust_quantile=1.5), "robust_quantile"),
        (dict(final_weight=-1.0), "final_weight"),
        (dict(settle_weight=float("nan")), "settle_weight"),
        (dict(tilt_penalty=float("inf")), "tilt_penalty"),
        (dict(speed_penalty=-1.0), "speed_penalty"),
    ],
)
def test_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mc.FitnessOptions(**kwargs)


def test_final_weight_adds_the_final_state(short_cheetah, knots):
    plain = mc.make_fitness(short_cheetah, 20, "native")
    heavy = mc.make_fitness(short_cheetah, 20, "native", final_weight=4.0)
    m = plain.metrics(knots, 0.1)
    cost = plain._state_stats(m.final_qpos, jnp.zeros(4))[0]
    np.testing.assert_allclose(heavy(knots, 0.1), m.utility - 4.0 * cost, rtol=1e-5)


def test_settle_weight_spreads_over_the_end_window(short_cheetah, knots):
    # Every-step sampling: the plain utility is -sum of per-state costs, so both sides are exact.
    task = dataclasses.replace(short_cheetah, settle_time=0.1)  # 20 of the 80 steps, 21 states
    plain = mc.make_fitness(task, 20, "native", sample="every_step")
    settled = mc.make_fitness(task, 20, "native", sample="every_step", settle_weight=6.0)
    m = plain.metrics(knots, 0.1, trajectory=True)
    window = m.trajectory[:, -(task.settle_steps + 1) :]
    costs = plain._state_stats(window, jnp.zeros(window.shape[:2]))[0]
    assert costs.shape == (4, 21)
    expected = np.asarray(m.utility) - 6.0 * np.mean(np.asarray(costs), axis=1)
    np.testing.assert_allclose(settled(knots, 0.1), expected, rtol=1e-5)


def test_curriculum_with_perturbed_episodes(short_cheetah, compiled_names):
    options = mc.FitnessOptions(episodes=2, height_noise=0.02)
    config = mc.CurriculumConfig(
        heights=(0.0, 0.05, 0.1),
        generations=2,
        population=6,
        backend="native",
        seed=4,
        continue_on_failure=True,
        fitness_options=options,
    )
    r = mc.run_curriculum(short_cheetah, config)
    assert compiled_names().count("jit(_advance)") == 1  # a new stage's draw is data
    for s in r.stages:
        assert 0.0 <= s.success_rate <= 1.0 and np.isfinite(s.robust_utility)
        assert s.summary()["success_rate"] == s.success_rate
    # A stage never ends worse than its warm start under the search's own (robust) objective.
    fitness = mc.make_fitness(short_cheetah, 20, "native", options=options)
    for s in r.stages[1:]:
        key = jax.random.fold_in(jax.random.PRNGKey(4), 2_000_000 + s.index)
        envs = dict(box_height=s.env["box_height"])
        start = fitness(jnp.asarray(s.initial_knots)[None], mc.EnvParams(**envs), key)
        best = fitness(jnp.asarray(s.best_knots)[None], mc.EnvParams(**envs), key)
        assert float(best[0]) >= float(start[0]) - 1e-4
    assert r.env_steps == 3 * 2 * 6 * 2 * short_cheetah.num_steps * short_cheetah.n_substeps


def test_gated_curriculum_counts_the_nominal_rollout_and_checks_its_stages(short_cheetah):
    options = mc.FitnessOptions(episodes=2, height_noise=0.02, robust_gate=True)
    config = mc.CurriculumConfig(
        heights=(0.0, 0.05),
        generations=2,
        population=6,
        backend="native",
        seed=4,
        continue_on_failure=True,
        fitness_options=options,
        check=mc.CheckConfig(episodes=2),  # the check's own fitness is the nominal one, ungated
    )
    r = mc.run_curriculum(short_cheetah, config)
    assert robust.rollouts_per_member(options) == 3
    assert r.env_steps == 2 * 2 * 6 * 3 * short_cheetah.num_steps * short_cheetah.n_substeps
    for s in r.stages:
        # The report's robust utility is the perturbed episodes' mean, without the gate's offset.
        assert s.robust_utility > robust.GATE_OFFSET / 2 and 0.0 <= s.success_rate <= 1.0
        assert s.check["replay"]["utility"] == s.best_utility
    assert mc.CurriculumConfig.from_dict(config.to_dict()) == config


def test_tilt_penalty_charges_only_past_the_limit(short_laikago):
    # 0.4 s is too short to tip over; a 30 degree limit makes the +2.5 rad motion (tilt ~38 deg) pass it.
    task = dataclasses.replace(short_laikago, max_tilt=float(np.deg2rad(30.0)))
    knots = jnp.zeros((3, 20, 6)).at[1].set(2.5).at[2].set(-2.5)
    plain = mc.make_fitness(task, 20, "native")
    penalised = mc.make_fitness(task, 20, "native", tilt_penalty=50.0)
    m = plain.metrics(knots, 0.0)
    over = np.maximum(np.cos(task.max_tilt) - np.asarray(m.min_uprightness), 0.0)
    assert over[0] == 0.0 and over[1] > 0.05 and over[2] == 0.0
    np.testing.assert_allclose(penalised(knots, 0.0), np.asarray(m.utility) - 50.0 * over, rtol=1e-6)


def test_speed_penalty_charges_only_past_the_settle_speed(short_laikago):
    # 0.1 s end window; a 0.3 m/s limit that the home pose held (settling onto its feet) keeps and
    # the +-1.5 rad motions exceed.
    task = dataclasses.replace(short_laikago, settle_time=0.1, settle_speed=0.3)
    knots = jnp.zeros((3, 20, 6)).at[1].set(1.5).at[2].set(-1.5)
    plain = mc.make_fitness(task, 20, "native")
    penalised = mc.make_fitness(task, 20, "native", speed_penalty=7.0)
    m = plain.metrics(knots, 0.0)
    too_fast = np.maximum(np.asarray(m.end_speed) - task.settle_speed, 0.0)
    assert too_fast[0] == 0.0 and too_fast[1] > 0.05 and too_fast[2] > 0.05
    np.testing.assert_allclose(penalised(knots, 0.0), np.asarray(m.utility) - 7.0 * too_fast, rtol=1e-6)
    # It charges, never rewards, and leaves the success test alone.
    pm = penalised.metrics(knots, 0.0)
    np.testing.assert_array_equal(np.asarray(pm.success), np.asarray(m.success))
