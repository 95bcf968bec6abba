"""MJX's Warp implementation (``FitnessOptions(mjx_impl="warp")``) against C MuJoCo and MJX's JAX one.

Warp runs its kernels on the CPU too, slowly: these tests keep to a few members and 0.4 s.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_curriculum as mc
from mjx_curriculum import _native, _warp
from mjx_curriculum._mjx import mjx

needs_warp = pytest.mark.skipif(not _warp.available(), reason="warp-lang is not installed")

QPOS_TOL = 2e-3  # m or rad: float32 against float64 over 0.4 s of calm controls, as for MJX's JAX one


def calm_knots(key, pop, task):
    return 0.15 * jax.random.normal(key, (pop, 20, task.action_dim))


@pytest.fixture(scope="module")
def warp_laikago(short_laikago):
    fitness = mc.make_fitness(short_laikago, 20, "mjx", mjx_impl="warp")
    return fitness, jax.jit(functools.partial(fitness.metrics, trajectory=True))


@needs_warp
@pytest.mark.parametrize("name", ["short_laikago", "short_cheetah"])
def test_warp_matches_c_mujoco_step_by_step(name, request):
    task = request.getfixturevalue(name)
    fitness = mc.make_fitness(task, 20, "mjx", mjx_impl="warp")
    knots = calm_knots(jax.random.PRNGKey(1), 2, task)
    m = jax.jit(functools.partial(fitness.metrics, trajectory=True))(knots, 0.2)
    ctrl = np.asarray(task.action_to_ctrl(mc.decode(fitness.basis, knots)))
    for i in range(2):
        err = np.max(
            np.abs(
                np.asarray(m.trajectory[i])
                - _native.mj_step_qpos(task, ctrl[i], env=mc.EnvParams(box_height=0.2))
            )
        )
        assert err < QPOS_TOL, err


@needs_warp
def test_warp_reads_the_environment(warp_laikago, short_laikago):
    # Model fields edited inside the trace reach Warp's kernels: motors at a millionth of their
    # torque let the robot sink, as they do in C MuJoCo.
    _, metrics = warp_laikago
    ctrl = np.tile(short_laikago.home_ctrl, (short_laikago.num_steps, 1))
    weak_env = mc.EnvParams(box_height=0.1, force_scale=1e-6)
    weak = metrics(jnp.zeros((1, 20, 6)), weak_env)
    ref = _native.mj_step_qpos(short_laikago, ctrl, env=weak_env)
    assert float(weak.trajectory[0, -1, 2]) < 0.4
    np.testing.assert_allclose(np.asarray(weak.trajectory[0]), ref, atol=QPOS_TOL)


@needs_warp
def test_warp_matches_jax_impl_utility(warp_laikago, mjx_fitness):
    knots = calm_knots(jax.random.PRNGKey(2), 3, warp_laikago[0].task)
    a, b = warp_laikago[1](knots, 0.3), mjx_fitness[1](knots, 0.3)
    np.testing.assert_allclose(a.utility, b.utility, rtol=1e-3)
    np.testing.assert_array_equal(a.success, b.success)


@needs_warp
def test_warp_under_a_vmap_over_environments(warp_laikago):
    # Each environment of a caller's vmap reaches its own members (Warp numbers the worlds across
    # both vmaps; each member carries its own copy of the edited model fields).
    fitness, _ = warp_laikago
    knots = calm_knots(jax.random.PRNGKey(6), 2, fitness.task)
    envs = mc.EnvParams(
        box_height=jnp.array([0.1, 0.1]),
        friction_scale=jnp.ones(2),
        force_scale=jnp.ones(2),
        mass_scale=jnp.array([1.0, 1.5]),
    )
    both = jax.jit(jax.vmap(lambda e: fitness.metrics(knots, e).utility))(envs)
    assert float(jnp.max(jnp.abs(both[0] - both[1]))) > 3e-3
    for r in range(2):
        env = jax.tree.map(lambda x, r=r: x[r], envs)
        np.testing.assert_allclose(both[r], jax.jit(fitness.metrics)(knots, env).utility, rtol=1e-5)


@needs_warp
def test_warp_one_compile_across_environments(warp_laikago, count_compiles):
    _, metrics = warp_laikago
    knots = calm_knots(jax.random.PRNGKey(3), 2, warp_laikago[0].task)
    envs = [
        mc.EnvParams(box_height=jnp.float32(h), friction_scale=jnp.float32(f))
        for h, f in ((0.0, 1.0), (0.2, 0.7), (0.4, 1.2))
    ]
    jax.block_until_ready(metrics(knots, envs[0]))
    with count_compiles() as counter:
        for env in envs[1:]:
            jax.block_until_ready(metrics(knots, env).final_qpos)
    assert counter.count == 0


@needs_warp
def test_warp_perturbed_episodes_are_each_episode(short_laikago):
    # R episodes vmapped over R models in one call give what R separate nominal calls give.
    fitness = mc.make_fitness(short_laikago, 20, "mjx", mjx_impl="warp", episodes=2, mass_noise=0.5)
    nominal = dataclasses.replace(fitness.options, episodes=1, mass_noise=0.0)
    single = jax.jit(mc.make_fitness(short_laikago, 20, "mjx", options=nominal).metrics)
    knots = calm_knots(jax.random.PRNGKey(4), 2, short_laikago)
    ep = jax.jit(fitness.episode_metrics)(knots, 0.1, jax.random.PRNGKey(5))
    assert float(jnp.abs(ep.envs.mass_scale[0] - ep.envs.mass_scale[1])) > 0.01
    # The two episodes' outcomes differ by far more than the tolerance: each must match its own.
    assert float(jnp.max(jnp.abs(ep.utility[0] - ep.utility[1]))) > 3e-3
    for r in range(2):
        env = jax.tree.map(lambda x, r=r: x[r], ep.envs)
        np.testing.assert_allclose(ep.utility[r], single(knots, env).utility, rtol=1e-5)


def _warp_model_and_data(task, env, worlds, qpos=None):
    model = mc.tasks.with_env(_warp.model(task.mj_model), env, task)
    qpos = task.home_qpos if qpos is None else qpos
    data = _warp.data(task.mj_model, worlds).replace(
        qpos=jnp.asarray(qpos, jnp.float32), ctrl=jnp.asarray(task.home_ctrl, jnp.float32)
    )
    return model, _warp.with_static_geoms(model, data)


def _over_the_box(task, height):
    """The home pose over the box's middle, its feet 1 cm above a box ``height`` (m, may be traced) tall."""
    qpos = jnp.asarray(task.home_qpos, jnp.float32)
    return qpos.at[0].set(float(task.mj_model.geom_pos[task._ids["box"], 0])).at[2].add(height + 0.01)


@needs_warp
@pytest.mark.parametrize("height", [0.0, 0.4])
def test_warp_robot_stands_on_the_box(short_laikago, height):
    # Set down 1 cm above the box's top, the robot stands on it in Warp as in MJX's JAX
    # implementation. Warp's kinematics never moves the world's geoms, and its broadphase reads
    # the bounding box in its own layout: with either left as compiled, the robot fell through
    # the resized box to the floor (about 0.47 m) on every box height.
    task, env = short_laikago, mc.EnvParams(box_height=height)
    qpos = _over_the_box(task, height)
    ctrl = jnp.asarray(np.tile(task.home_ctrl, (100, 1)), jnp.float32)
    model, data = _warp_model_and_data(task, env, 1, qpos)
    data, warp_qpos, _ = jax.jit(functools.partial(_warp.steps, substeps=task.n_substeps))(model, data, ctrl)
    box = task._ids["box"]
    np.testing.assert_array_equal(data.geom_xpos[box], model.geom_pos[box])

    jax_model = mc.tasks.with_env(task.mjx_model, env, task)

    def step(d, u):
        d = d.replace(ctrl=u)
        for _ in range(task.n_substeps):
            d = mjx.step(jax_model, d)
        return d, d.qpos

    jax_data = mjx.make_data(task.mjx_model).replace(qpos=jnp.asarray(qpos, jnp.float32))
    jax_qpos = jax.jit(lambda d: jax.lax.scan(step, d, ctrl)[1])(jax_data)
    assert float(jnp.min(warp_qpos[:, 2])) > height + 0.4  # standing on the box's top
    # The two implementations' trunk heights differ by up to 3 mm here (its slide along the top, by
    # up to 1.4 cm, is left out: not what this test is about).
    np.testing.assert_allclose(np.asarray(warp_qpos[:, 2]), np.asarray(jax_qpos[:, 2]), atol=1e-2)


@needs_warp
def test_warp_box_heights_under_a_vmap(short_laikago):
    # Two worlds in one call, each with its own box (as the perturbed episodes' height noise makes
    # them): set down on each, the robot stands on its own world's box.
    task, heights = short_laikago, jnp.array([0.0, 0.4])
    ctrl = jnp.asarray(np.tile(task.home_ctrl, (25, 1)), jnp.float32)
    base = _warp.data(task.mj_model, 2).replace(ctrl=jnp.asarray(task.home_ctrl, jnp.float32))

    def world(h):
        model = mc.tasks.with_env(_warp.model(task.mj_model), mc.EnvParams(box_height=h), task)
        data = _warp.with_static_geoms(model, base.replace(qpos=_over_the_box(task, h)))
        return _warp.steps(model, data, ctrl, task.n_substeps)[1][:, 2]

    z = np.asarray(jax.jit(jax.vmap(world))(heights))
    assert z.shape == (2, 25)
    assert np.all(z[0] < 0.6) and np.all(z[1] > 0.8), z[:, -1]
    np.testing.assert_allclose(z[1] - z[0], 0.4, atol=5e-3)


@needs_warp
def test_warp_fitness_places_the_box(short_laikago, monkeypatch):
    # The fitness's Warp rollout starts from data whose box is where the edited model puts it.
    box, seen = short_laikago._ids["box"], []
    real = _warp.with_static_geoms

    def spy(model, data):
        out = real(model, data)
        jax.debug.callback(lambda xpos: seen.append(np.asarray(xpos)), out.geom_xpos[box])
        return out

    monkeypatch.setattr(_warp, "with_static_geoms", spy)
    fitness = mc.make_fitness(short_laikago, 20, "mjx", mjx_impl="warp")
    jax.block_until_ready(jax.jit(fitness.metrics)(jnp.zeros((2, 20, 6)), mc.EnvParams(box_height=0.3)))
    centre = short_laikago.mj_model.geom_pos[box]
    np.testing.assert_allclose(seen[0], [centre[0], centre[1], 0.15], atol=1e-6)  # top at 0.3 m


def _assert_same_states(actual, desired, err_msg="", atol=1e-5):
    # The same bits on the CPU. Warp's GPU kernels are not bitwise repeatable (item 33 of
    # benchmarks/NOTES.md: the same knots evaluated twice differ), so there: float32 rounding, as
    # on one H100, where 0.4 s of these calm controls differed by up to 1.8e-7.
    if jax.default_backend() == "cpu":
        np.testing.assert_array_equal(actual, desired, err_msg=err_msg)
    else:
        np.testing.assert_allclose(actual, desired, rtol=0, atol=atol, err_msg=err_msg)


@needs_warp
def test_warp_chunks_are_mjx_steps(short_laikago):
    # K control steps in one call into Warp are K rounds of MJX's own mjx.step: on the CPU, the
    # same bits, for the fitness's chunks of 50 and 1 and for the one-world call.
    task, env = short_laikago, mc.EnvParams(box_height=0.2, friction_scale=0.8)
    knots = calm_knots(jax.random.PRNGKey(7), 3, task)
    runs = {}
    for chunk in (50, 1):
        fitness = mc.make_fitness(task, 20, "mjx", mjx_impl="warp", warp_chunk=chunk)
        assert fitness.warp_chunk == chunk
        runs[chunk] = jax.jit(functools.partial(fitness.metrics, trajectory=True))(knots, env)
    # The controls the rollouts were given: decoded again, they could differ in their last bits.
    ctrl = runs[1].controls
    np.testing.assert_array_equal(runs[50].controls, ctrl)
    model, data = _warp_model_and_data(task, env, 3)

    def mjx_steps(u_seq):
        def step(d, u):
            d = mjx.step(model, d.replace(ctrl=u))
            return d, d.qpos

        return jax.lax.scan(step, data, u_seq)[1]

    ref = np.asarray(jax.jit(jax.vmap(mjx_steps))(ctrl))
    for chunk, m in runs.items():
        _assert_same_states(np.asarray(m.trajectory[:, 1:]), ref, err_msg=f"chunk {chunk}")
    _assert_same_states(runs[50].utility, runs[1].utility, atol=1e-4)
    # One world, outside any vmap, two physics steps per control step.
    model, data = _warp_model_and_data(task, env, 1)
    d, qpos, qvel = jax.jit(functools.partial(_warp.steps, substeps=2))(model, data, ctrl[0, :5])
    assert qpos.shape == (5, task.mj_model.nq) and qvel.shape == (5, task.mj_model.nv)
    want = data
    for i in range(5):
        want = mjx.step(model, mjx.step(model, want.replace(ctrl=ctrl[0, i])))
        _assert_same_states(qpos[i], want.qpos)
        _assert_same_states(qvel[i], want.qvel)
    _assert_same_states(d.qpos, want.qpos)


def test_warp_chunk_divides_the_episode(short_laikago, short_cheetah):
    assert short_laikago.num_steps == 200 and short_cheetah.num_steps == 80
    for task, chunk, want in ((short_laikago, 50, 50), (short_cheetah, 50, 40), (short_laikago, 7, 5)):
        fitness = mc.make_fitness(task, 20, "native", warp_chunk=chunk)
        assert fitness.warp_chunk == want
    with pytest.raises(ValueError, match="warp_chunk must be an integer >= 1"):
        mc.FitnessOptions(warp_chunk=0)


def test_env_model_fields_are_what_with_env_edits(short_laikago):
    # The Warp path copies these fields per member under the episodes' vmap: none may be missing.
    base = short_laikago.mjx_model
    env = mc.EnvParams(box_height=0.3, friction_scale=0.5, force_scale=0.5, mass_scale=1.5)
    edited = mc.tasks.with_env(base, env, short_laikago)
    changed = {
        f.name
        for f in base.fields()
        if f.name not in ("opt", "stat", "_impl")
        and not np.array_equal(np.asarray(getattr(base, f.name)), np.asarray(getattr(edited, f.name)))
    }
    assert changed == set(mc.tasks.ENV_MODEL_FIELDS)


def test_warp_options_refused():
    with pytest.raises(ValueError, match="mjx_impl must be one of"):
        mc.FitnessOptions(mjx_impl="cuda")
    with pytest.raises(ValueError, match="no gradient"):
        mc.FitnessOptions(mjx_impl="warp", gradient_window=10)


def test_missing_warp_is_one_clear_error(short_laikago, monkeypatch):
    monkeypatch.setattr(_warp, "available", lambda: False)
    with pytest.raises(ImportError, match="pip install 'mjx_curriculum\\[warp\\]'"):
        mc.make_fitness(short_laikago, 20, "mjx", mjx_impl="warp")
    # The native backend never needs it.
    assert mc.make_fitness(short_laikago, 20, "native", mjx_impl="warp").backend == "native"
