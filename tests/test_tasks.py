import dataclasses
import subprocess
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import mjx_curriculum as mc
from mjx_curriculum import constants as C
from mjx_curriculum import tasks as tasks_lib


def test_import_prints_nothing():
    # MJX announces on stdout that its optional Warp implementation is missing; the package, which
    # does not use it, keeps every command's output free of that notice.
    out = subprocess.run(
        [sys.executable, "-c", "import mjx_curriculum"], capture_output=True, text=True, check=True
    )
    assert out.stdout == ""
    assert "warp" not in out.stderr.lower()


def test_registry_and_unknown_name():
    assert set(mc.tasks.names()) == {"laikago_jump", "half_cheetah_jump"}
    with pytest.raises(ValueError, match="laikago_jump"):
        mc.tasks.get("hopper")


def test_models_compile_with_paper_sizes(laikago, cheetah):
    m = laikago.mj_model
    assert (m.nq, m.nv, m.nu) == (19, 18, 12)  # the paper's 19-number state
    assert m.opt.timestep == pytest.approx(0.002)  # 500 Hz
    assert laikago.num_steps == 2000 and laikago.n_substeps == 1
    assert mujoco.mj_getTotalmass(m) == pytest.approx(13.7 + 4 * (1.10 + 1.53 + 0.24), abs=1e-6)
    c = cheetah.mj_model
    assert (c.nq, c.nu) == (9, 6)
    np.testing.assert_allclose(c.actuator_gear[:, 0], [120, 90, 60, 120, 60, 30])
    for task in (laikago, cheetah):
        mx = mjx.put_model(task.mj_model)
        assert mx.nq == task.mj_model.nq


def test_joint_ranges_are_radians(laikago):
    m = laikago.mj_model
    hip = m.joint("FR_hip").range
    np.testing.assert_allclose(hip, np.deg2rad([-50, 60]), atol=1e-5)
    np.testing.assert_allclose(m.joint("FR_calf").range, np.deg2rad([-159, -35]), atol=1e-5)
    np.testing.assert_allclose(m.actuator("FR_thigh").forcerange, [-55, 55])


def test_inertias_are_physical(laikago):
    m = laikago.mj_model
    for b in range(1, m.nbody):
        i = m.body_inertia[b]
        assert np.all(i > 0), m.body(b).name
        assert i[0] + i[1] >= i[2] - 1e-9 and i[1] + i[2] >= i[0] - 1e-9  # triangle inequality


def test_laikago_holds_home_for_two_seconds(laikago):
    m = laikago.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(C.HOME_KEY).id)
    z0 = d.qpos[2]
    for _ in range(1000):
        mujoco.mj_step(m, d)
    assert abs(d.qpos[2] - z0) < 0.05
    assert laikago.uprightness(jnp.asarray(d.qpos)) > 0.99


@pytest.mark.parametrize("h", [0.0, 0.2, 0.4])
def test_box_geometry(laikago, h):
    model = tasks_lib.with_box_height(laikago.mjx_model, h, laikago)
    box = laikago.mj_model.geom(C.OBSTACLE_GEOM).id
    size, pos = np.asarray(model.geom_size[box]), np.asarray(model.geom_pos[box])
    top, bottom = pos[2] + size[2], pos[2] - size[2]
    assert top == pytest.approx(h, abs=1e-6)
    if h >= C.MIN_BOX_THICKNESS:
        assert bottom == pytest.approx(0.0, abs=1e-6)
    assert size[1] * 2 >= 3.0  # spans the width the robot could walk around
    assert laikago.box_near_x < laikago.goal_position[0] and laikago.box_far_x < laikago.goal_position[0]
    # The C model edited by the native backend gets the same geometry.
    host = mujoco.MjModel.from_xml_path(str(laikago.scene))
    tasks_lib.apply_env_host(host, tasks_lib.EnvParams(box_height=h), laikago)
    np.testing.assert_allclose(host.geom_size[box], size, atol=1e-6)
    np.testing.assert_allclose(host.geom_pos[box], pos, atol=1e-6)


def test_box_height_is_traceable(laikago):
    f = jax.jit(lambda h: tasks_lib.with_box_height(laikago.mjx_model, h, laikago).geom_size)
    box = laikago.mj_model.geom(C.OBSTACLE_GEOM).id
    assert float(f(0.3)[box, 2]) == pytest.approx(0.15)
    assert float(f(0.1)[box, 2]) == pytest.approx(0.05)


def test_env_params_apply_friction_and_force(laikago):
    env = tasks_lib.EnvParams(box_height=0.1, friction_scale=0.5, force_scale=2.0)
    model = tasks_lib.with_env(laikago.mjx_model, env, laikago)
    floor = laikago.mj_model.geom(C.FLOOR_GEOM).id
    assert float(model.geom_friction[floor, 0]) == pytest.approx(0.5)
    np.testing.assert_allclose(model.actuator_forcerange[1], [-110, 110])


def test_robot_cannot_pass_through_tall_box(laikago):
    """Thrown at the 0.4 m box at 4 m/s, no collision geom ever ends up inside it."""
    m = mujoco.MjModel.from_xml_path(str(laikago.scene))
    tasks_lib.apply_env_host(m, tasks_lib.EnvParams(box_height=0.4), laikago)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(C.HOME_KEY).id)
    d.qvel[0] = 4.0
    colliders = [g for g in range(m.ngeom) if m.geom_contype[g] and m.geom_bodyid[g] > 0]
    near, far, tol = laikago.box_near_x, laikago.box_far_x, 0.02
    max_x = -np.inf
    for _ in range(750):
        mujoco.mj_step(m, d)
        for g in colliders:
            x, _, z = d.geom_xpos[g]
            r = m.geom_rbound[g] if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE else 0.0
            inside = (near + tol < x - r) and (x + r < far - tol) and (z + r < 0.4 - tol)
            assert not inside, f"{m.geom(g).name} inside the box at x={x:.3f}, z={z:.3f}"
        max_x = max(max_x, d.qpos[0])
    assert near - 0.45 < max_x < far  # it reached the box and did not get through or over


def test_whole_lower_leg_collides_with_the_box(laikago):
    """Every point from knee to foot lies inside a geom the obstacle collides with (no shank clipping)."""
    m = laikago.mj_model
    box = m.geom(C.OBSTACLE_GEOM).id
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(C.HOME_KEY).id)
    mujoco.mj_forward(m, d)
    for leg in C.LAIKAGO_LEGS:
        calf = m.body(f"{leg}_calf").id
        geoms = [
            g
            for g in range(m.ngeom)
            if m.geom_bodyid[g] == calf and (m.geom_contype[g] & m.geom_conaffinity[box])
        ]
        knee, foot = d.xpos[calf], d.geom_xpos[m.geom(f"{leg}_foot").id]
        for s in np.linspace(0.0, 1.0, 26):
            p = knee + s * (foot - knee)
            assert any(_inside(m, d, g, p) for g in geoms), f"{leg} lower leg at {s:.2f} not covered"


def test_box_contacts_are_stiff(laikago):
    """Dropped 0.3 m onto the 0.2 m box, no geom sinks 1 cm into it (default soft contacts: 2.1 cm)."""
    m = mujoco.MjModel.from_xml_path(str(laikago.scene))
    tasks_lib.apply_env_host(m, tasks_lib.EnvParams(box_height=0.2), laikago)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(C.HOME_KEY).id)
    d.qpos[0], d.qpos[2] = 0.45, 0.48 + 0.2 + 0.3
    box, deepest = m.geom(C.OBSTACLE_GEOM).id, 0.0
    for _ in range(500):
        mujoco.mj_step(m, d)
        for c in d.contact[: d.ncon]:
            if box in (c.geom1, c.geom2):
                deepest = min(deepest, c.dist)
    assert deepest > -0.01, f"a geom sank {-deepest:.3f} m into the box"


def _inside(m, d, g, p) -> bool:
    local = d.geom_xmat[g].reshape(3, 3).T @ (p - d.geom_xpos[g])
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
        return bool(np.linalg.norm(local) <= m.geom_size[g, 0])
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
        axis = np.clip(local[2], -m.geom_size[g, 1], m.geom_size[g, 1])
        return bool(np.linalg.norm(local - np.array([0.0, 0.0, axis])) <= m.geom_size[g, 0])
    return False


def test_action_map_mirrors_left_right(laikago):
    a = jnp.array([0.1, 0.2, -0.3, 0.05, -0.1, 0.2])
    ctrl = np.asarray(laikago.action_to_ctrl(a))
    home = laikago.home_ctrl
    off = ctrl - home
    names = C.LAIKAGO_JOINTS
    fr, fl = names.index("FR_hip"), names.index("FL_hip")
    assert off[fl] == pytest.approx(0.1, abs=1e-6) and off[fr] == pytest.approx(-0.1, abs=1e-6)
    assert off[names.index("FR_thigh")] == pytest.approx(off[names.index("FL_thigh")])
    assert off[names.index("RL_calf")] == pytest.approx(0.2, abs=1e-6)
    big = np.asarray(laikago.action_to_ctrl(jnp.full(6, 100.0)))
    np.testing.assert_allclose(
        big,
        laikago.mj_model.actuator_ctrlrange[:, 1] * (big > 0) + np.minimum(big, 0) * (big <= 0),
        atol=1e-5,
    )


def test_independent_action_map_gives_the_mirrored_controls_and_physics(short_laikago, cheetah):
    task, lift = tasks_lib.with_action_map(short_laikago, "independent")
    assert task.action_dim == 12 and tasks_lib.action_map(task) == "independent"
    assert tasks_lib.action_map(short_laikago) == "mirrored"
    # One copy per task, so fitnesses built from it share its host state.
    assert tasks_lib.with_action_map(short_laikago, "independent")[0] is task
    assert tasks_lib.with_action_map(short_laikago, "mirrored")[0] is short_laikago
    assert tasks_lib.with_action_map(cheetah, "independent")[0] is cheetah  # already one action per actuator
    rng = np.random.default_rng(1)
    knots6 = (0.3 * rng.standard_normal((3, 20, 6))).astype(np.float32)
    knots12 = knots6 @ lift.T.astype(np.float32)
    basis = mc.make_basis(20, short_laikago.duration, short_laikago.control_dt)
    ctrl6 = short_laikago.action_to_ctrl(mc.decode(basis, jnp.asarray(knots6)))
    ctrl12 = task.action_to_ctrl(mc.decode(basis, jnp.asarray(knots12)))
    np.testing.assert_allclose(np.asarray(ctrl12), np.asarray(ctrl6), atol=1e-6)
    # The same controls are the same rollout: equal utilities in C MuJoCo.
    u6 = mc.make_fitness(short_laikago, 20, "native")(jnp.asarray(knots6), 0.1)
    u12 = mc.make_fitness(task, 20, "native")(jnp.asarray(knots12), 0.1)
    np.testing.assert_allclose(np.asarray(u12), np.asarray(u6), rtol=1e-5)
    # An asymmetric action is one the mirrored map cannot make.
    one_leg = np.zeros(12, np.float32)
    one_leg[C.LAIKAGO_JOINTS.index("FL_thigh")] = 0.2
    off = np.asarray(task.action_to_ctrl(jnp.asarray(one_leg))) - task.home_ctrl
    assert off[C.LAIKAGO_JOINTS.index("FL_thigh")] == pytest.approx(0.2, abs=1e-6)
    assert off[C.LAIKAGO_JOINTS.index("FR_thigh")] == pytest.approx(0.0, abs=1e-7)
    with pytest.raises(ValueError, match="unknown action map 'diagonal'"):
        tasks_lib.with_action_map(short_laikago, "diagonal")


def test_match_knots_lifts_mirrored_knots_beside_independent_ones(laikago):
    k6, k12 = np.ones((20, 6), np.float32), np.zeros((20, 12), np.float32)
    task, (a,) = tasks_lib.match_knots(laikago, [k6])
    assert task is laikago and a is k6
    task, (a, b) = tasks_lib.match_knots(laikago, [k6, k12])
    assert task.action_dim == 12 and b is k12
    np.testing.assert_allclose(a, k6 @ laikago.mirror.T)
    with pytest.raises(ValueError, match="6 \\(mirrored\\) or 12 \\(independent\\) columns, got 7"):
        tasks_lib.match_knots(laikago, [np.zeros((20, 7))])


def test_task_refuses_a_mirror_of_the_wrong_shape(laikago):
    with pytest.raises(ValueError, match="mirror must have shape"):
        dataclasses.replace(laikago, action_dim=12)


def test_success_test(laikago):
    q = jnp.asarray(laikago.home_qpos)
    assert not bool(laikago.is_success(q))  # at the start
    goal = q.at[0].set(laikago.goal_position[0])
    assert bool(laikago.is_success(goal))
    upside_down = goal.at[3:7].set(jnp.array([0.0, 1.0, 0.0, 0.0]))
    assert not bool(laikago.is_success(upside_down))
    on_box = q.at[0].set(laikago.box_far_x - 0.1)
    assert not bool(laikago.is_success(on_box))
    # A somersault that lands upright at the goal is not a jump: the torso must never tilt past 90 degrees.
    assert bool(laikago.is_success(goal, jnp.asarray(0.3)))
    assert not bool(laikago.is_success(goal, jnp.asarray(-0.2)))


def test_metrics_track_the_lowest_uprightness(native_fitness, short_laikago):
    _, metrics = native_fitness
    knots = jnp.zeros((2, 20, 6)).at[1].set(2.5)  # home pose held; a violent motion that tips the torso
    m = metrics(knots, 0.0)
    traj = np.asarray(m.trajectory)
    lowest = np.asarray(short_laikago.uprightness(traj)).min(axis=1)
    np.testing.assert_allclose(m.min_uprightness, lowest, atol=1e-5)
    assert float(m.min_uprightness[0]) > 0.999


def test_check_env_rejects_bad_values(laikago):
    with pytest.raises(ValueError, match="box_height"):
        laikago.check_env(tasks_lib.EnvParams(box_height=-0.1))
    with pytest.raises(ValueError, match="box_height"):
        laikago.check_env(tasks_lib.EnvParams(box_height=5.0))
    with pytest.raises(ValueError, match="friction_scale"):
        laikago.check_env(tasks_lib.EnvParams(friction_scale=0.0))


def test_cheetah_final_box_at_least_torso_height(cheetah):
    assert cheetah.heights[-1] >= cheetah.goal_position[1]
    assert np.allclose(np.diff(cheetah.heights), 0.05)


def _standing(task, pos, frames):
    """A trajectory ``(frames, nq)`` holding the home pose with the torso at ``pos`` (frames, 3)."""
    q = np.tile(task.home_qpos, (frames, 1))
    q[:, 0:3] = pos
    return jnp.asarray(q)


def test_success_needs_a_settled_end(laikago):
    n, w, dt = laikago.num_steps, laikago.settle_steps, laikago.control_dt
    assert w == 250  # 0.5 s of 2 ms steps
    goal = np.asarray(laikago.goal_position)
    # Standing at the goal throughout: passes.
    still = _standing(laikago, np.tile(goal, (n + 1, 1)), n + 1)
    assert bool(laikago.trajectory_success(still))
    # A lunge that crosses the goal at 2 m/s and is inside the sphere only at the end: fails.
    t = np.arange(n + 1) * dt
    lunge = np.tile(goal, (n + 1, 1))
    lunge[:, 0] += 2.0 * (t - t[-1])
    lunge_q = _standing(laikago, lunge, n + 1)
    assert bool(laikago.is_success(lunge_q[-1], jnp.asarray(1.0)))  # the final snapshot alone passes
    assert not bool(laikago.trajectory_success(lunge_q))
    # Inside the sphere for the whole window but drifting at 0.8 m/s: too fast.
    drift = np.tile(goal, (n + 1, 1))
    drift[:, 0] += np.clip(0.8 * (t - t[-1] + 0.25), -0.2, 0.2)
    drift_q = _standing(laikago, drift, n + 1)
    assert np.max(np.asarray(laikago.end_speeds(drift_q))[-w - 1 :]) == pytest.approx(0.8, rel=1e-3)
    assert not bool(laikago.trajectory_success(drift_q))
    # The pose test covers every state of the window: arriving one step late fails. (Speed is left
    # out here: the step into the sphere is fast.)
    fast_ok = dataclasses.replace(laikago, settle_speed=1e6)
    for arrive, ok in ((n - w + 1, False), (n - w, True)):
        late = np.tile(goal, (n + 1, 1))
        late[:arrive, 0] -= 0.3  # outside the 0.25 m sphere
        assert bool(fast_ok.trajectory_success(_standing(laikago, late, n + 1))) is ok
    # The statistics one by one.
    assert not bool(laikago.is_success(still[-1], end_speed=jnp.asarray(0.6)))
    assert bool(laikago.is_success(still[-1], end_speed=jnp.asarray(0.4)))
    assert not bool(laikago.is_success(still[-1], window_at_goal=jnp.asarray(False)))
    with pytest.raises(ValueError, match="every control step"):
        laikago.trajectory_success(still[::2])
    with pytest.raises(ValueError, match="settle_time"):
        dataclasses.replace(laikago, settle_time=-0.1)
    with pytest.raises(ValueError, match="settle_speed"):
        dataclasses.replace(laikago, settle_speed=0.0)


@pytest.mark.parametrize("backend", ["native", "mjx"])
def test_fitness_tracks_the_settled_end_test(short_laikago, backend):
    # The goal is the home pose, so holding it can pass; the window (0.06 s) is part of the 0.1 s episode.
    home = short_laikago.home_qpos
    task = dataclasses.replace(
        short_laikago, duration=0.1, goal_position=tuple(home[0:3]), clearance=-10.0, settle_time=0.06
    )
    fitness = mc.make_fitness(task, 20, backend)
    knots = jnp.zeros((3, 20, 6)).at[1].set(2.5).at[2].set(0.05)
    m = jax.jit(lambda k: fitness.metrics(k, 0.0, trajectory=True))(knots)
    traj = m.trajectory
    assert traj.shape[1] == task.num_steps + 1
    w = task.settle_steps
    expected_speed = np.max(np.asarray(task.end_speeds(traj))[:, -(w + 1) :], axis=1)
    np.testing.assert_allclose(m.end_speed, expected_speed, rtol=1e-4, atol=1e-4)
    np.testing.assert_array_equal(m.success, task.trajectory_success(traj))
    assert bool(m.success[0]) and not bool(m.success[1])  # holding still passes; the violent motion does not
    assert float(m.end_speed[1]) > task.settle_speed > float(m.end_speed[0])
