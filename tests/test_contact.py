"""The torso body on the box: the gap against MuJoCo, its time in the fitness, the penalty and the test."""

import copy
import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mjx_curriculum as mc
from mjx_curriculum import tasks as tasks_lib


def _random_poses(task, h, rng, count):
    qs = []
    for _ in range(count):
        q = task.home_qpos.copy()
        if task.body == "free":
            q[0], q[2] = rng.uniform(0.0, 1.3), rng.uniform(h - 0.05, h + 0.3)
            axis = rng.normal(size=3)
            angle = rng.uniform(-0.8, 0.8)
            q[3:7] = np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis / np.linalg.norm(axis)]
        else:  # torso height h - 0.05 .. h + 0.3 (its body sits 0.7 m above rootz = 0)
            q[0], q[1], q[2] = rng.uniform(0.3, 2.1), rng.uniform(h - 0.75, h - 0.4), rng.uniform(-0.8, 0.8)
        qs.append(q)
    return np.asarray(qs)


def _mujoco_gaps(task, h, qs, geoms):
    """MuJoCo's smallest ``mj_geomDistance`` between the geoms (ids) and the box, per pose."""
    m = copy.deepcopy(task.mj_model)
    tasks_lib.apply_env_host(m, mc.EnvParams(box_height=h), task)
    d = mujoco.MjData(m)
    box = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "obstacle")
    ref = []
    for q in qs:
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        ref.append(min(mujoco.mj_geomDistance(m, d, int(g), box, 10.0, None) for g in geoms))
    return np.asarray(ref)


def _assert_gaps_agree(gap, ref, min_apart, min_touching):
    apart = (ref > 1e-3) & (gap > 1e-3)
    assert apart.sum() > min_apart and (ref <= 0).sum() > min_touching  # both kinds of pose are sampled
    np.testing.assert_allclose(gap[apart], ref[apart], atol=2e-5)
    # Touching agrees wherever MuJoCo's distance is reliable (not deep inside the box, where its
    # capsule-box distance can read positive).
    shallow = ref > -0.02
    assert np.mean((gap[shallow] <= 1e-3) == (ref[shallow] <= 1e-3)) > 0.97


@pytest.mark.parametrize("name", ["laikago_jump", "half_cheetah_jump"])
def test_gap_matches_mujoco_geom_distance(name):
    task, h = mc.tasks.get(name), 0.3
    geoms = [mujoco.mj_name2id(task.mj_model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in task.body_geoms]
    qs = _random_poses(task, h, np.random.default_rng(0), 300)
    gap = np.asarray(task.body_box_gap(jnp.asarray(qs, jnp.float32), h))
    _assert_gaps_agree(gap, _mujoco_gaps(task, h, qs, geoms), 100, 30)


@pytest.mark.parametrize("name", ["laikago_jump", "half_cheetah_jump"])
def test_robot_gap_matches_mujoco_geom_distance(name):
    # Every robot geom that collides with the box, legs and feet in any pose (joints moved too).
    task, h = mc.tasks.get(name), 0.3
    geoms = task._box_colliders[0]
    names = {mujoco.mj_id2name(task.mj_model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in geoms}
    if name == "laikago_jump":
        assert names == {"trunk_collision"} | {
            f"{leg}_{p}" for leg in ("FR", "FL", "RR", "RL") for p in ("foot", "shank")
        }
    else:
        assert len(names) == 8
    rng = np.random.default_rng(1)
    qs = _random_poses(task, h, rng, 300)
    qs[:, 7 if task.body == "free" else 3 :] += rng.uniform(-0.6, 0.6, (len(qs), len(task.joint_names)))
    # Raised, so that the legs meet the box's top as often as the torso does.
    qs[:, 2 if task.body == "free" else 1] += 0.2
    gap = np.asarray(jax.jit(task.robot_box_gap)(jnp.asarray(qs, jnp.float32), h))
    _assert_gaps_agree(gap, _mujoco_gaps(task, h, qs, geoms), 60, 60)
    # Flat ground: the sunk slab is level with the floor, and standing on it is no touch.
    assert np.all(np.isinf(np.asarray(task.robot_box_gap(jnp.asarray(qs[:4], jnp.float32), 0.0))))


def test_body_geoms_are_checked(laikago):
    with pytest.raises(ValueError, match="no geom"):
        dataclasses.replace(laikago, body_geoms=("tail",)).body_box_gap(jnp.zeros(19), 0.1)
    with pytest.raises(ValueError, match="capsule of the torso body"):
        dataclasses.replace(laikago, body_geoms=("FR_foot",)).body_box_gap(jnp.zeros(19), 0.1)
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="max_body_contact"):
            dataclasses.replace(laikago, max_body_contact=bad)
    assert np.isinf(np.asarray(dataclasses.replace(laikago, body_geoms=()).body_box_gap(jnp.zeros(19), 0.1)))
    with pytest.raises(ValueError, match="end_off_box must be a bool"):
        dataclasses.replace(laikago, end_off_box=1)


@pytest.fixture(scope="module")
def box_under_trunk(tmp_path_factory, laikago):
    """The Laikago's scene with the box moved under its trunk, between its legs (x -0.12 .. 0.12 m)."""
    folder = tmp_path_factory.mktemp("under")
    scene = laikago.scene.read_text()
    moved = scene.replace('pos="0.65 0 0.30" size="0.25 2.0 0.30"', 'pos="0 0 0.30" size="0.12 2.0 0.30"')
    assert moved != scene
    (folder / "scene.xml").write_text(moved)
    (folder / "laikago.xml").write_text((laikago.scene.parent / "laikago.xml").read_text())
    # A test that standing anywhere passes, except for the trunk's contact.
    return dataclasses.replace(
        laikago,
        scene=folder / "scene.xml",
        duration=0.4,
        success_radius=1e3,
        upright_angle=np.pi,
        clearance=-1e3,
        settle_speed=1e3,
        max_tilt=np.pi,
    )


@pytest.mark.parametrize("backend", ["native", "mjx"])
def test_contact_time_penalty_and_test(box_under_trunk, backend):
    task = box_under_trunk
    knots = jnp.zeros((3, 20, 6)).at[1].set(0.3).at[2].set(-0.3)
    plain = mc.make_fitness(task, 20, backend)
    strict = dataclasses.replace(task, max_body_contact=0.1)
    # One compile per fitness: the box height is data, not a constant of the program.
    strict_fitness = mc.make_fitness(strict, 20, backend)
    plain_metrics = jax.jit(lambda k, h: plain.metrics(k, h, trajectory=True))
    strict_metrics = jax.jit(lambda k, h: strict_fitness.metrics(k, h, trajectory=True))
    for h, touched in ((0.30, False), (0.41, True)):
        m = plain_metrics(knots, h)
        gap = np.asarray(task.body_box_gap(m.trajectory, h))
        counted = np.sum(gap <= tasks_lib.BODY_CONTACT_GAP, axis=1) * task.control_dt
        np.testing.assert_allclose(m.body_contact_time, counted, atol=1e-6)
        assert (float(m.body_contact_time[0]) > 0.1) is touched  # the home pose held: on the box at 0.41 m
        # The penalty charges per second of contact; the test fails past the limit, in both the
        # fitness and the trajectory form.
        # (Compared on the native backend only: two separately compiled MJX programs round
        # differently, and a resting contact turns that into other contact steps.)
        if backend == "native":
            pen = mc.make_fitness(task, 20, backend, contact_penalty=5.0)
            np.testing.assert_allclose(pen(knots, h), np.asarray(m.utility) - 5.0 * counted, rtol=1e-6)
        sm = strict_metrics(knots, h)
        np.testing.assert_array_equal(sm.success, counted <= 0.1 + 1e-6)
        np.testing.assert_array_equal(sm.success, strict.trajectory_success(sm.trajectory, h))
        assert bool(m.success[0])  # the untested default passes every member here
    with pytest.raises(ValueError, match="box_height"):
        strict.trajectory_success(sm.trajectory)
