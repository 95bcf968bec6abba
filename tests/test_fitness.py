import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_curriculum as mc
from mjx_curriculum import _native
from mjx_curriculum.fitness import DIVERGED_UTILITY

# Float32 MJX against float64 C MuJoCo over 200 steps (0.4 s) of smooth controls.
QPOS_TOL = 2e-3  # m or rad
UTILITY_RTOL = 1e-3


def smooth_knots(key, pop, scale=0.15):
    # Calm motions: at 0.3 rad the contact sequence is already chaotic (see docs/fitness.md).
    return scale * jax.random.normal(key, (pop, 20, 6))


def c_mujoco_qpos(task, ctrl):
    """Reference: mj_step in float64 on one control sequence (steps, nu)."""
    return _native.mj_step_qpos(task, ctrl)


def test_shapes_and_backend(mjx_fitness):
    fitness, metrics = mjx_fitness
    assert fitness.backend == "mjx"
    m = metrics(smooth_knots(jax.random.PRNGKey(0), 4), 0.2)
    assert m.utility.shape == (4,)
    assert m.final_position.shape == (4, 3)
    assert m.trajectory.shape == (4, fitness.task.num_steps + 1, 19)
    assert bool(jnp.all(jnp.isfinite(m.utility)))
    # The controls applied are the knots' decode, whichever backend.
    assert m.controls.shape == (4, fitness.task.num_steps, 12)
    expected = fitness.task.action_to_ctrl(mc.decode(fitness.basis, smooth_knots(jax.random.PRNGKey(0), 4)))
    np.testing.assert_allclose(m.controls, expected, atol=1e-6)


def test_mjx_matches_c_mujoco_step_by_step(mjx_fitness, short_laikago):
    fitness, metrics = mjx_fitness
    knots = smooth_knots(jax.random.PRNGKey(1), 2)
    m = metrics(knots, 0.0)
    ctrl = np.asarray(short_laikago.action_to_ctrl(mc.decode(fitness.basis, knots)))
    for i in range(2):
        ref = c_mujoco_qpos(short_laikago, ctrl[i])
        err = np.max(np.abs(np.asarray(m.trajectory[i]) - ref))
        assert err < QPOS_TOL, err


def test_reference_step_loop_applies_the_environment(mjx_fitness, short_laikago):
    # The float64 reference follows the same EnvParams as the rollouts: with the motors at a
    # millionth of their torque the robot sinks; as written it holds itself up.
    ctrl = np.tile(short_laikago.home_ctrl, (short_laikago.num_steps, 1))
    weak = _native.mj_step_qpos(short_laikago, ctrl, env=mc.EnvParams(force_scale=1e-6))
    strong = _native.mj_step_qpos(short_laikago, ctrl, env=mc.EnvParams(box_height=0.1))
    assert strong[-1, 2] > 0.45 and weak[-1, 2] < strong[-1, 2] - 0.05
    # And it agrees with the MJX rollout in that environment.
    m = mjx_fitness[1](jnp.zeros((1, 20, 6)), mc.EnvParams(box_height=0.1))
    np.testing.assert_allclose(np.asarray(m.trajectory[0]), strong, atol=QPOS_TOL)


def test_native_matches_mjx_on_short_horizon(mjx_fitness, native_fitness):
    knots = smooth_knots(jax.random.PRNGKey(2), 3)
    a = mjx_fitness[1](knots, 0.2)
    b = native_fitness[1](knots, 0.2)
    assert native_fitness[0].backend == "native"
    np.testing.assert_allclose(a.utility, b.utility, rtol=UTILITY_RTOL)
    np.testing.assert_allclose(a.trajectory, b.trajectory, atol=QPOS_TOL)


def test_utility_matches_definition(native_fitness, short_laikago):
    """J = -sum over the knot times of ||x_t - g||, quaternion sign-invariant, from the trajectory."""
    fitness, metrics = native_fitness
    knots = smooth_knots(jax.random.PRNGKey(3), 2)
    m = metrics(knots, 0.0)
    goal = np.concatenate([short_laikago.goal_position, [1, 0, 0, 0], short_laikago.home_joints])
    for i in range(2):
        traj = np.asarray(m.trajectory[i], np.float64)
        total = 0.0
        for k in fitness.basis.knot_steps:
            x = traj[min(k, len(traj) - 1)]
            d1, d2 = x - goal, x.copy()
            d2[3:7] = x[3:7] + goal[3:7]
            d2[:3] -= goal[:3]
            d2[7:] -= goal[7:]
            total += np.sqrt(min(d1 @ d1, d2 @ d2))
        assert float(m.utility[i]) == pytest.approx(-total, rel=1e-4)


def test_quaternion_sign_is_one_orientation(native_fitness, short_laikago):
    fitness, _ = native_fitness
    q = jnp.asarray(short_laikago.home_qpos).at[3:7].set(jnp.array([0.9, 0.1, 0.3, 0.3]) / 1.0)
    q_neg = q.at[3:7].set(-q[3:7])
    c1 = fitness._state_stats(q, jnp.float32(0))[0]
    c2 = fitness._state_stats(q_neg, jnp.float32(0))[0]
    assert float(c1) == pytest.approx(float(c2), rel=1e-6)


def test_divergence_never_poisons(native_fitness):
    _fitness, metrics = native_fitness
    knots = smooth_knots(jax.random.PRNGKey(4), 5)
    knots = knots.at[1].set(jnp.nan).at[2].set(jnp.inf).at[3].set(1e30).at[4, 3, 2].set(-jnp.inf)
    m = metrics(knots, 0.4)
    assert bool(jnp.all(jnp.isfinite(m.utility)))
    assert bool(m.diverged[1]) and bool(m.diverged[2])
    assert not bool(m.diverged[0])
    assert float(m.utility[1]) == DIVERGED_UTILITY
    valid = m.utility[~m.diverged]
    assert bool(jnp.all(valid > DIVERGED_UTILITY))
    assert not bool(jnp.any(m.success[m.diverged]))


def test_blow_up_is_flagged(short_laikago):
    # A |qvel| limit below what a real motion reaches flags it as diverged, with the worst utility.
    fitness = mc.make_fitness(short_laikago, 20, "native", max_qvel=1e-3)
    m = jax.jit(fitness.metrics)(smooth_knots(jax.random.PRNGKey(5), 2, 1.0), 0.0)
    assert bool(jnp.all(m.diverged))
    assert bool(jnp.all(m.utility == DIVERGED_UTILITY))


def test_one_compile_across_heights(mjx_fitness, count_compiles):
    _, metrics = mjx_fitness
    knots = smooth_knots(jax.random.PRNGKey(6), 4)
    jax.block_until_ready(metrics(knots, jnp.float32(0.0)))
    with count_compiles() as counter:
        results = [metrics(knots, jnp.float32(h)).final_qpos for h in (0.0, 0.2, 0.4)]
        jax.block_until_ready(results)
    assert counter.count == 0
    env = mc.EnvParams(
        box_height=jnp.float32(0.1), friction_scale=jnp.float32(0.7), force_scale=jnp.float32(0.9)
    )
    jax.block_until_ready(metrics(knots, env))
    with count_compiles() as counter:
        jax.block_until_ready(
            metrics(knots, env.replace(friction_scale=jnp.float32(0.3), force_scale=jnp.float32(0.5)))
        )
    assert counter.count == 0


def test_box_height_changes_the_outcome(mjx_fitness):
    # The height is real data in the compiled program: a tall box under a standing robot is felt.
    _, metrics = mjx_fitness
    knots = jnp.zeros((1, 20, 6))
    low, high = metrics(knots, 0.0), metrics(knots, 0.4)
    assert float(low.utility[0]) == pytest.approx(float(high.utility[0]), rel=1e-3)  # box is ahead, not under


def test_embedding_jit_vmap_scan(native_fitness):
    fitness = native_fitness[0]
    knots = smooth_knots(jax.random.PRNGKey(7), 3)
    heights = jnp.array([0.0, 0.2, 0.4])
    per_height = jax.jit(jax.vmap(fitness, in_axes=(None, 0)))(knots, heights)
    assert per_height.shape == (3, 3)

    def body(carry, h):
        return carry + jnp.sum(fitness(knots, h)), None

    total, _ = jax.jit(lambda: jax.lax.scan(body, 0.0, heights))()
    np.testing.assert_allclose(total, jnp.sum(per_height), rtol=1e-5)


def test_grad_through_mjx(short_laikago):
    task = dataclasses.replace(short_laikago, duration=0.04)  # 20 steps keeps the compile small
    fitness = mc.make_fitness(task, 5, "mjx", iterations=1)
    knots = smooth_knots(jax.random.PRNGKey(8), 1)[:, :5]
    g = jax.jit(jax.grad(lambda k: jnp.sum(fitness(k, 0.0))))(knots)
    assert g.shape == knots.shape
    assert bool(jnp.all(jnp.isfinite(g)))
    assert float(jnp.linalg.norm(g)) > 0


def test_auto_backend_on_cpu(short_laikago):
    assert jax.default_backend() == "cpu"
    assert mc.make_fitness(short_laikago).backend == "native"


@pytest.mark.parametrize(
    "knots, env, match",
    [
        (jnp.zeros((2, 19, 6)), 0.0, "knots must have shape"),
        (jnp.zeros((20, 6)), 0.0, "knots must have shape"),
        (jnp.zeros((2, 20, 6), jnp.int32), 0.0, "floating"),
        (jnp.zeros((2, 20, 6)), -0.1, "box_height"),
        (jnp.zeros((2, 20, 6)), 0.9, "box_height"),
    ],
)
def test_bad_input(native_fitness, knots, env, match):
    with pytest.raises(ValueError, match=match):
        native_fitness[0](knots, env)


def test_bad_backend_and_options(short_laikago):
    with pytest.raises(ValueError, match="unknown backend"):
        mc.make_fitness(short_laikago, backend="gpu")
    with pytest.raises(ValueError, match="unknown fitness options"):
        mc.make_fitness(short_laikago, weight=2)
    with pytest.raises(ValueError, match="sample"):
        mc.make_fitness(short_laikago, sample="sometimes")
    with pytest.raises(ValueError, match="unroll"):
        mc.make_fitness(short_laikago, unroll=0)


def test_native_backend_runs_c_mujoco_at_its_converged_cap(short_laikago):
    # The scenes' 4 Newton iterations suit MJX; C MuJoCo runs NATIVE_ITERATIONS unless told otherwise.
    def cap(backend="native", task=short_laikago, **options):
        return mc.make_fitness(task, 20, backend, **options).task.mj_model.opt.iterations

    assert short_laikago.mj_model.opt.iterations == 4
    assert cap() == mc.NATIVE_ITERATIONS == 20
    assert cap(native_iterations=None) == 4  # the scene's, as run folders from before the option
    assert cap(native_iterations=7) == 7
    assert cap(iterations=3, native_iterations=7) == 3  # the explicit cap wins, on either backend
    assert cap("mjx") == 4 and cap("mjx", native_iterations=7) == 4 and cap("mjx", iterations=3) == 3
    assert cap(task=mc.tasks.with_solver(short_laikago, 9)) == 9  # a task's own solver is kept
    # Two native fitnesses of one task share one solver copy, and so one native thread pool.
    assert (
        mc.make_fitness(short_laikago, 20, "native").task is mc.make_fitness(short_laikago, 5, "native").task
    )
    for bad in (0, True, 2.5):
        with pytest.raises(ValueError, match="native_iterations"):
            mc.FitnessOptions(native_iterations=bad)


def test_unroll_changes_speed_only(short_cheetah):
    task = dataclasses.replace(short_cheetah, duration=0.1)
    knots = smooth_knots(jax.random.PRNGKey(4), 3)
    plain = jax.jit(mc.make_fitness(task, 20, "mjx"))(knots, 0.1)
    unrolled = jax.jit(mc.make_fitness(task, 20, "mjx", unroll=2))(knots, 0.1)
    np.testing.assert_allclose(unrolled, plain, rtol=1e-5, atol=1e-5)


def test_every_step_option_and_weights(short_laikago):
    knots = smooth_knots(jax.random.PRNGKey(9), 2)
    base = mc.make_fitness(short_laikago, backend="native")
    every = mc.make_fitness(short_laikago, backend="native", sample="every_step")
    no_joints = mc.make_fitness(short_laikago, backend="native", joint_weight=0.0)
    u_base, u_every, u_nj = base(knots), every(knots), no_joints(knots)
    assert bool(jnp.all(u_every < u_base))  # 200 terms instead of ~20
    assert bool(jnp.all(u_nj > u_base))  # dropping a part only shrinks each norm


def test_backends_agree_holding_home_for_full_episode(laikago):
    """A calm motion: the zero knots hold the home pose for the whole 4 s Laikago episode."""
    knots = jnp.zeros((1, 20, 6))
    mjx_m = jax.jit(mc.make_fitness(laikago, 20, "mjx").metrics)(knots, 0.4)
    nat_m = jax.jit(mc.make_fitness(laikago, 20, "native").metrics)(knots, 0.4)
    np.testing.assert_allclose(mjx_m.final_qpos, nat_m.final_qpos, atol=QPOS_TOL)
    np.testing.assert_allclose(mjx_m.utility, nat_m.utility, rtol=UTILITY_RTOL)
    assert abs(float(nat_m.final_position[0, 2]) - 0.48) < 0.05  # still standing after 2000 steps


def test_native_member_outcome_does_not_depend_on_the_population(native_fitness):
    # A member's controls, and so its chaotic rollout, are the same bits alone and in any population:
    # a search's best must score the same when the stage evaluates it alone.
    fitness, _ = native_fitness
    knots = 0.3 * jax.random.normal(jax.random.PRNGKey(11), (24, 20, 6))
    evaluate = jax.jit(fitness.metrics)
    batch = evaluate(knots, 0.1)
    for i in range(0, 24, 5):
        alone = evaluate(knots[i : i + 1], 0.1)
        np.testing.assert_array_equal(np.asarray(alone.utility), np.asarray(batch.utility[i : i + 1]))
        np.testing.assert_array_equal(np.asarray(alone.final_qpos), np.asarray(batch.final_qpos[i : i + 1]))
