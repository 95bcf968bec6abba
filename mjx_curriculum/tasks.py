"""The two jumping tasks: scenes, goals, success tests and action maps.

A :class:`Task` is a frozen description of one robot's box-jump problem. It
knows nothing about search. Environment parameters that a curriculum may
interpolate (box height, friction scale, actuator force scale) live in
:class:`EnvParams`, a pytree of scalars, and are applied to an ``mjx.Model`` by
:func:`with_env`; they are data, so changing them never recompiles.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from mjx_curriculum import constants as C
from mjx_curriculum._mjx import mjx

__all__ = [
    "ACTION_MAPS",
    "EnvParams",
    "Task",
    "action_map",
    "apply_env_host",
    "get",
    "match_knots",
    "names",
    "with_action_map",
    "with_box_height",
    "with_env",
    "with_solver",
]

# Action maps a task can search through (with_action_map): "mirrored" is the task's own (the
# Laikago's 6-D left/right-mirrored action, as in the paper); "independent" gives every actuator
# its own action dimension (12 for the Laikago; the cheetah's map is that already).
ACTION_MAPS = ("mirrored", "independent")


@struct.dataclass
class EnvParams:
    """Interpolable environment parameters (all scalars, all traceable).

    Attributes:
      box_height: obstacle height, m; 0 is flat ground.
      friction_scale: multiplies the floor's and obstacle's sliding friction.
      force_scale: multiplies every actuator's force limit.
      mass_scale: multiplies the torso body's mass and rotational inertia (a
        payload; the legs keep theirs).
    """

    box_height: jax.Array | float = 0.0
    friction_scale: jax.Array | float = 1.0
    force_scale: jax.Array | float = 1.0
    mass_scale: jax.Array | float = 1.0

    @classmethod
    def of(cls, env: EnvParams | float | jax.Array) -> EnvParams:
        """``env`` itself, or an ``EnvParams`` with that box height."""
        if isinstance(env, EnvParams):
            return env
        return cls(box_height=env)


# A torso-body geom this close to the box (m) counts as touching it: resting contacts sit at a gap of
# about zero, a little above or below in float32.
BODY_CONTACT_GAP = 1.0e-3


@dataclasses.dataclass(frozen=True, eq=False)
class Task:
    """One robot's box-jump task.

    Attributes:
      name: registry name.
      scene: path of the scene MJCF.
      body: ``"free"`` (floating base, quaternion) or ``"planar"`` (x, z, pitch).
      duration: T, episode length, s.
      control_dt: s between control updates (a multiple of the timestep).
      goal_position: torso goal, m: ``(x, y, z)`` for a free body, ``(x, z)`` planar.
      success_radius: torso within this distance of the goal over the end window, m.
      upright_angle: largest tilt of the torso from upright over the end window, rad.
      max_tilt: largest tilt of the torso from upright at any time of the
        episode, rad (default 90 degrees: a somersault over the box that lands
        upright is not a jump).
      settle_time: the end test must hold at every control step of the last
        ``settle_time`` s of the episode (clipped to the episode), s (default
        0.5: a lunge through the goal sphere at the final instant is not a
        landing).
      settle_speed: largest torso speed over that window, m/s (finite
        differences of the torso position between control steps; default 0.5:
        a torso in flight gains 4.9 m/s in 0.5 s, so the robot must stand).
      clearance: the torso must end at least this far past the box's far face, m.
      heights: default curriculum of box heights, m (the last is the target).
      max_box_height: largest height the scene supports, m.
      action_dim: length of the search's action vector.
      action_scale: a unit of action is this many ctrl units (rad for servos).
      mirror: ``(nu, action_dim)`` map from action to ctrl offsets.
      joint_names: actuated joints, in qpos order.
      solver: ``(iterations, ls_iterations)`` overriding the scene's solver options.
      body_geoms: capsules of the torso body (not the legs) whose contact with
        the box is timed (``Metrics.body_contact_time``): a jump lands on its
        feet; a robot that lies on the box and slides off touches it with these.
      max_body_contact: the success test also asks that they touch the box for
        at most this long over the episode, s (default infinite: not tested;
        experiments' ``--max-body-contact``).
      end_off_box: the success test also asks that no part of the robot touch
        the box in the final state (:meth:`robot_box_gap`): a jump ends with all
        its feet off the box, not stretched from the box top to the floor beyond
        it (default off; experiments' ``--end-off-box``).
    """

    name: str
    scene: Path
    body: Literal["free", "planar"]
    duration: float
    control_dt: float
    goal_position: tuple[float, ...]
    success_radius: float
    upright_angle: float
    clearance: float
    heights: tuple[float, ...]
    max_box_height: float
    action_dim: int
    action_scale: float
    mirror: np.ndarray
    joint_names: tuple[str, ...]
    solver: tuple[int | None, int | None] = (None, None)  # (iterations, ls_iterations) overrides
    max_tilt: float = float(np.deg2rad(90.0))
    settle_time: float = 0.5
    settle_speed: float = 0.5
    body_geoms: tuple[str, ...] = ()
    max_body_contact: float = float("inf")
    end_off_box: bool = False

    def __post_init__(self):
        if np.ndim(self.mirror) != 2 or np.shape(self.mirror) != (len(self.joint_names), self.action_dim):
            raise ValueError(
                f"mirror must have shape (nu, action_dim) = ({len(self.joint_names)}, {self.action_dim}), "
                f"got {np.shape(self.mirror)}"
            )
        if not isinstance(self.end_off_box, bool):
            raise ValueError(f"end_off_box must be a bool, got {self.end_off_box!r}")
        if not (self.max_body_contact >= 0):  # also refuses NaN
            raise ValueError(f"max_body_contact must be >= 0 s, got {self.max_body_contact}")
        if not (np.isfinite(self.settle_time) and self.settle_time >= 0):
            raise ValueError(f"settle_time must be finite and >= 0, got {self.settle_time}")
        if not (np.isfinite(self.settle_speed) and self.settle_speed > 0):
            raise ValueError(f"settle_speed must be finite and > 0, got {self.settle_speed}")

    # ---- compiled models -------------------------------------------------------------
    @property
    def mj_model(self) -> mujoco.MjModel:
        """The compiled C model (shared; copy it before editing)."""
        return _load_model(str(self.scene), self.solver)

    @property
    def mjx_model(self) -> mjx.Model:
        """The model on the default JAX device."""
        return _put_model(str(self.scene), self.solver)

    @functools.cached_property
    def _ids(self) -> dict:
        m = self.mj_model
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, C.HOME_KEY)
        box = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, C.OBSTACLE_GEOM)
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, C.FLOOR_GEOM)
        torso = int(m.site_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, C.TORSO_SITE)])
        return {
            "key": key,
            "box": box,
            "floor": floor,
            "box_pos": np.array(m.geom_pos[box]),
            "box_size": np.array(m.geom_size[box]),
            "friction": np.array(m.geom_friction[[floor, box], 0]),
            "forcerange": np.array(m.actuator_forcerange),
            "torso_body": torso,
            "torso_mass": float(m.body_mass[torso]),
            "torso_inertia": np.array(m.body_inertia[torso]),
            "body_capsules": self._body_capsules(m, torso),
        }

    def _body_capsules(self, m: mujoco.MjModel, torso: int) -> np.ndarray:
        """``(G, 3, 3)``: per body geom its centre, its axis' half vector (torso frame, m) and (radius, 0, 0)."""
        out = []
        for name in self.body_geoms:
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
            if g < 0:
                raise ValueError(f"task {self.name!r}: no geom {name!r} in {self.scene}")
            if m.geom_bodyid[g] != torso or m.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
                raise ValueError(
                    f"task {self.name!r}: body geom {name!r} must be a capsule of the torso body"
                )
            axis = np.zeros(9)
            mujoco.mju_quat2Mat(axis, m.geom_quat[g])
            half = axis.reshape(3, 3)[:, 2] * m.geom_size[g, 1]
            out.append([m.geom_pos[g], half, [m.geom_size[g, 0], 0.0, 0.0]])
        return np.asarray(out, np.float64).reshape(-1, 3, 3)

    @functools.cached_property
    def _box_colliders(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The robot's geoms that collide with the box: ids, half-lengths (0 for a sphere) and radii, m."""
        m = self.mj_model
        box = self._ids["box"]
        ids, half, radius = [], [], []
        for g in range(m.ngeom):
            collides = (m.geom_contype[g] & m.geom_conaffinity[box]) or (
                m.geom_conaffinity[g] & m.geom_contype[box]
            )
            if g == box or m.geom_bodyid[g] == 0 or not collides:
                continue
            kind = int(m.geom_type[g])
            if kind not in (int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CAPSULE)):
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
                raise ValueError(
                    f"task {self.name!r}: geom {name!r} collides with the box and is not a sphere or "
                    "a capsule; robot_box_gap measures only those"
                )
            ids.append(g)
            half.append(m.geom_size[g, 1] if kind == int(mujoco.mjtGeom.mjGEOM_CAPSULE) else 0.0)
            radius.append(m.geom_size[g, 0])
        return np.asarray(ids, np.int32), np.asarray(half), np.asarray(radius)

    # ---- geometry ---------------------------------------------------------------------
    @property
    def n_substeps(self) -> int:
        """Physics steps per control step."""
        return round(self.control_dt / self.mj_model.opt.timestep)

    @property
    def num_steps(self) -> int:
        """Control steps in one episode."""
        return round(self.duration / self.control_dt)

    @property
    def box_far_x(self) -> float:
        """x of the obstacle's far face, m."""
        return float(self._ids["box_pos"][0] + self._ids["box_size"][0])

    @property
    def box_near_x(self) -> float:
        """x of the obstacle's near face, m."""
        return float(self._ids["box_pos"][0] - self._ids["box_size"][0])

    @property
    def home_qpos(self) -> np.ndarray:
        return np.array(self.mj_model.key_qpos[self._ids["key"]])

    @property
    def home_ctrl(self) -> np.ndarray:
        return np.array(self.mj_model.key_ctrl[self._ids["key"]])

    @property
    def home_joints(self) -> np.ndarray:
        return self.home_qpos[self._joint_slice]

    @property
    def _joint_slice(self) -> slice:
        return slice(7, None) if self.body == "free" else slice(3, None)

    @property
    def state_dim(self) -> int:
        """Length of the paper's state x_t (19 for the Laikago)."""
        return self.mj_model.nq

    # ---- state views (pure jnp; qpos of shape (..., nq)) -------------------------------
    def torso_position(self, qpos: jax.Array) -> jax.Array:
        """World torso position: ``(..., 3)`` free, ``(..., 2)`` = (x, z) planar; m."""
        if self.body == "free":
            return qpos[..., 0:3]
        z0 = float(self.mj_model.body(C.CHEETAH_TORSO).pos[2])
        return jnp.stack([qpos[..., 0], qpos[..., 1] + z0], axis=-1)

    def orientation(self, qpos: jax.Array) -> jax.Array:
        """Unit quaternion ``(..., 4)`` free; ``(cos, sin)`` of pitch ``(..., 2)`` planar."""
        if self.body == "free":
            return qpos[..., 3:7]
        return jnp.stack([jnp.cos(qpos[..., 2]), jnp.sin(qpos[..., 2])], axis=-1)

    @property
    def goal_orientation(self) -> np.ndarray:
        return np.array([1.0, 0.0, 0.0, 0.0]) if self.body == "free" else np.array([1.0, 0.0])

    def joints(self, qpos: jax.Array) -> jax.Array:
        """Actuated joint angles ``(..., n_joints)``, rad."""
        return qpos[..., self._joint_slice]

    def uprightness(self, qpos: jax.Array) -> jax.Array:
        """Cosine of the torso's tilt from upright: 1 upright, -1 upside down."""
        if self.body == "free":
            q = qpos[..., 3:7] / jnp.linalg.norm(qpos[..., 3:7], axis=-1, keepdims=True)
            _w, x, y, _ = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
            return 1.0 - 2.0 * (x * x + y * y)  # world z of the body z axis
        return jnp.cos(qpos[..., 2])

    @property
    def settle_steps(self) -> int:
        """Control steps in the end window: states ``num_steps - settle_steps .. num_steps`` are tested."""
        return min(round(self.settle_time / self.control_dt), self.num_steps)

    def at_goal(self, qpos: jax.Array) -> jax.Array:
        """One state's end test: torso near the goal, upright and past the box. ``(...,)`` bool."""
        pos = self.torso_position(qpos)
        near = jnp.linalg.norm(pos - jnp.asarray(self.goal_position), axis=-1) <= self.success_radius
        upright = self.uprightness(qpos) >= np.cos(self.upright_angle)
        past = pos[..., 0] >= self.box_far_x + self.clearance
        return near & upright & past

    def is_success(
        self,
        qpos: jax.Array,
        min_uprightness: jax.Array | None = None,
        end_speed: jax.Array | None = None,
        window_at_goal: jax.Array | None = None,
        body_contact_time: jax.Array | None = None,
        end_box_gap: jax.Array | None = None,
    ) -> jax.Array:
        """The task's test from episode statistics.

        Args:
          qpos: the final state ``(..., nq)``; it must pass :meth:`at_goal`.
          min_uprightness: the episode's lowest :meth:`uprightness`: the torso
            never tilted beyond ``max_tilt``.
          end_speed: the largest torso speed over the end window, m/s: at most
            ``settle_speed``.
          window_at_goal: whether every state of the end window passed :meth:`at_goal`.
          body_contact_time: how long the ``body_geoms`` touched the box, s: at
            most ``max_body_contact``.
          end_box_gap: :meth:`robot_box_gap` of the final state, m: more than
            ``BODY_CONTACT_GAP`` (tested only with ``end_off_box``).

        Statistics left ``None`` are not tested. :meth:`trajectory_success` computes
        them all from a trajectory; the fitness tracks them during the rollout.
        """
        ok = self.at_goal(qpos)
        if min_uprightness is not None:
            ok = ok & (min_uprightness >= np.cos(self.max_tilt) - 1e-6)
        if end_speed is not None:
            ok = ok & (end_speed <= self.settle_speed)
        if window_at_goal is not None:
            ok = ok & window_at_goal
        if body_contact_time is not None and np.isfinite(self.max_body_contact):
            # Half a control step of slack: the time is a count of steps times control_dt in float32.
            ok = ok & (body_contact_time <= self.max_body_contact + 0.5 * self.control_dt)
        if end_box_gap is not None and self.end_off_box:
            ok = ok & (end_box_gap > BODY_CONTACT_GAP)
        return ok

    def body_box_gap(self, qpos: jax.Array, box_height: jax.Array | float) -> jax.Array:
        """Smallest gap between the ``body_geoms`` and the box (m, <= 0 touching): ``(...,)``.

        The box spans the scene's whole width, so the distance is taken in the
        x-z plane: between each capsule's axis (projected) and the box's
        rectangle, less the radius. That is exact while the axis is outside the
        box (the smallest of its points' distances to the rectangle, sampled at
        17 points including the ends, and of the box's corners' distances
        to the axis); a capsule sunk into the box reads ``-radius`` or less.
        tests/test_contact.py checks it against ``mujoco.mj_geomDistance``. A
        task without body geoms has an infinite gap.
        """
        caps = self._ids["body_capsules"]
        if caps.shape[0] == 0:
            return jnp.full(qpos.shape[:-1], jnp.inf, qpos.dtype)
        caps = jnp.asarray(caps, qpos.dtype)
        s = jnp.linspace(-1.0, 1.0, 17, dtype=qpos.dtype)
        local = caps[:, None, 0, :] + s[None, :, None] * caps[:, None, 1, :]  # (G, 17, 3) torso frame
        if self.body == "free":
            q = qpos[..., 3:7] / jnp.linalg.norm(qpos[..., 3:7], axis=-1, keepdims=True)
            # Rotate by q = (w, v): p + w t + v x t with t = 2 v x p.
            w, v = q[..., None, None, 0:1], q[..., None, None, 1:4]
            t = 2.0 * jnp.cross(v, local)
            world = local + w * t + jnp.cross(v, t) + qpos[..., None, None, 0:3]
            x, z = world[..., 0], world[..., 2]
        else:
            pitch = qpos[..., 2, None, None]
            c, sn = jnp.cos(pitch), jnp.sin(pitch)
            pos = self.torso_position(qpos)
            x = pos[..., 0, None, None] + c * local[..., 0] + sn * local[..., 2]
            z = pos[..., 1, None, None] - sn * local[..., 0] + c * local[..., 2]
        return self._segments_box_gap(x, z, caps[:, 2, 0], box_height)

    def robot_box_gap(self, qpos: jax.Array, box_height: jax.Array | float) -> jax.Array:
        """Smallest gap between the box and any part of the robot that collides with it (m, <= 0 touching): ``(...,)``.

        Every robot geom whose collision filter meets the box's (the Laikago's
        feet, shanks and trunk; all the cheetah's capsules), placed by the
        state's forward kinematics (``mjx.kinematics``) and measured in the x-z
        plane as :meth:`body_box_gap` measures the torso's. Spheres and capsules
        only. Infinite on a box lower than ``constants.MIN_BOX_THICKNESS``: flat
        ground, where the slab is level with the floor and standing on it is
        standing on the floor. tests/test_contact.py checks it against
        ``mujoco.mj_geomDistance``.
        """
        ids, half, radius = self._box_colliders
        qpos = jnp.asarray(qpos)
        lead = qpos.shape[:-1]
        model = self.mjx_model
        data0 = mjx.make_data(model)
        dtype = data0.qpos.dtype

        def frames(q):
            d = mjx.kinematics(model, data0.replace(qpos=q.astype(dtype)))
            return d.geom_xpos[ids], d.geom_xmat[ids][..., 2]  # centres, axes (G, 3)

        centre, axis = jax.vmap(frames)(qpos.reshape(-1, qpos.shape[-1]))
        s = jnp.linspace(-1.0, 1.0, 17, dtype=dtype)
        offset = axis[:, :, None, :] * jnp.asarray(half, dtype)[None, :, None, None] * s[None, None, :, None]
        points = centre[:, :, None, :] + offset  # (B, G, 17, 3)
        gap = self._segments_box_gap(points[..., 0], points[..., 2], jnp.asarray(radius, dtype), box_height)
        box_height = jnp.asarray(box_height, dtype)
        return jnp.where(box_height >= C.MIN_BOX_THICKNESS, gap, jnp.inf).reshape(lead)

    def _segments_box_gap(self, x: jax.Array, z: jax.Array, radius: jax.Array, box_height) -> jax.Array:
        """Capsules' gap to the box from samples of their axes ``(..., G, S)`` (x, z; ends first and last): ``(...,)``."""
        dx = jnp.maximum(jnp.maximum(self.box_near_x - x, x - self.box_far_x), 0.0)
        dz = jnp.maximum(jnp.maximum(z - box_height, -z), 0.0)  # the box stands on the floor
        points = jnp.min(jnp.sqrt(dx * dx + dz * dz), axis=-1)  # (..., G)
        # The box's corners to each axis segment (ends at samples 0 and -1).
        ax, az, bx, bz = x[..., 0], z[..., 0], x[..., -1], z[..., -1]
        ux, uz = bx - ax, bz - az
        dist = points
        for cx in (self.box_near_x, self.box_far_x):
            for cz in (box_height, 0.0):
                t = ((cx - ax) * ux + (cz - az) * uz) / jnp.maximum(ux * ux + uz * uz, 1e-12)
                t = jnp.clip(t, 0.0, 1.0)
                dist = jnp.minimum(dist, jnp.hypot(ax + t * ux - cx, az + t * uz - cz))
        return jnp.min(dist - radius, axis=-1)

    def end_speeds(self, qpos: jax.Array) -> jax.Array:
        """Torso speed between consecutive control-step states ``(..., steps + 1, nq)``: ``(..., steps)``, m/s."""
        pos = self.torso_position(qpos)
        return jnp.linalg.norm(jnp.diff(pos, axis=-2), axis=-1) / self.control_dt

    def trajectory_success(self, qpos: jax.Array, box_height: jax.Array | float | None = None) -> jax.Array:
        """The full test on a trajectory of every control-step state ``(..., num_steps + 1, nq)``.

        ``box_height`` (m) is needed only when ``max_body_contact`` is finite or
        ``end_off_box`` is on.
        """
        qpos = jnp.asarray(qpos)
        if qpos.shape[-2] != self.num_steps + 1:
            raise ValueError(
                f"expected {self.num_steps + 1} states (every control step), got {qpos.shape[-2]}"
            )
        contact = None
        if np.isfinite(self.max_body_contact):
            if box_height is None:
                raise ValueError("box_height is needed to test max_body_contact")
            touching = self.body_box_gap(qpos, box_height) <= BODY_CONTACT_GAP
            contact = jnp.sum(touching, axis=-1) * self.control_dt
        end_gap = None
        if self.end_off_box:
            if box_height is None:
                raise ValueError("box_height is needed to test end_off_box")
            end_gap = self.robot_box_gap(qpos[..., -1, :], box_height)
        # The window's states and the one before (the initial state stands in for its own predecessor).
        padded = jnp.concatenate([qpos[..., :1, :], qpos], axis=-2)
        tail = padded[..., -(self.settle_steps + 2) :, :]
        return self.is_success(
            qpos[..., -1, :],
            jnp.min(self.uprightness(qpos), axis=-1),
            jnp.max(self.end_speeds(tail), axis=-1),
            jnp.all(self.at_goal(tail[..., 1:, :]), axis=-1),
            contact,
            end_gap,
        )

    # ---- actions -------------------------------------------------------------------------
    def action_to_ctrl(self, actions: jax.Array) -> jax.Array:
        """Map actions ``(..., action_dim)`` to ``ctrl`` ``(..., nu)``.

        ``ctrl = clip(home_ctrl + action_scale * mirror @ action, ctrlrange)``.
        """
        m = self.mj_model
        offsets = jnp.einsum("ua,...a->...u", jnp.asarray(self.mirror, actions.dtype), actions)
        ctrl = jnp.asarray(self.home_ctrl, actions.dtype) + self.action_scale * offsets
        lo = jnp.asarray(m.actuator_ctrlrange[:, 0], actions.dtype)
        hi = jnp.asarray(m.actuator_ctrlrange[:, 1], actions.dtype)
        return jnp.clip(ctrl, lo, hi)

    def check_env(self, env: EnvParams) -> None:
        """Raise ``ValueError`` for concrete out-of-range values (traced ones pass)."""
        for field, lo, hi in (
            ("box_height", 0.0, self.max_box_height),
            ("friction_scale", 0.0, None),
            ("force_scale", 0.0, None),
            ("mass_scale", 0.0, None),
        ):
            value = getattr(env, field)
            if isinstance(value, jax.core.Tracer):
                continue
            arr = np.asarray(value, dtype=np.float64)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{field} must be finite, got {value}")
            if np.any(arr < lo) or (field != "box_height" and np.any(arr <= lo)):
                raise ValueError(f"{field} must be {'>= 0' if field == 'box_height' else '> 0'}, got {value}")
            if hi is not None and np.any(arr > hi + 1e-9):
                raise ValueError(f"{field} must be <= {hi} for task {self.name!r}, got {value}")


def with_box_height(model: mjx.Model, height: jax.Array | float, task: Task | None = None) -> mjx.Model:
    """The model with the obstacle's top at ``height`` (m) and its bottom on the floor.

    Jittable; ``height`` may be traced. Shapes never change, so a jitted rollout
    never recompiles for a new height. Heights below ``MIN_BOX_THICKNESS`` keep a
    slab of that thickness sunk into the floor, its top at ``height`` (0 is flat).
    Traced heights are clipped to ``[0, max_box_height]``.
    """
    box = mjx.name2id(model, mujoco.mjtObj.mjOBJ_GEOM, C.OBSTACLE_GEOM)
    limit = task.max_box_height if task is not None else float(model.geom_size[box, 2] * 2)
    h = jnp.clip(jnp.asarray(height, dtype=model.geom_size.dtype), 0.0, limit)
    half = jnp.maximum(h, C.MIN_BOX_THICKNESS) / 2
    size = model.geom_size[box].at[2].set(half)
    pos = model.geom_pos[box].at[2].set(h - half)
    # The box's bounding box in the geom's frame: centre 0, half-sizes. MJX's JAX implementation keeps
    # C MuJoCo's 6 numbers a geom, its Warp one rows of (centre, half-size); Warp's broadphase culls
    # every contact of a geom whose bounding box is wrong, so both layouts are written.
    aabb = jnp.concatenate([jnp.zeros_like(size), size]).reshape(model.geom_aabb[box].shape)
    return model.replace(
        geom_size=model.geom_size.at[box].set(size),
        geom_pos=model.geom_pos.at[box].set(pos),
        geom_rbound=model.geom_rbound.at[box].set(jnp.linalg.norm(size)),
        geom_aabb=model.geom_aabb.at[box].set(aabb),
    )


# The model fields that `with_env` edits (and nothing else).
ENV_MODEL_FIELDS = (
    "geom_size",
    "geom_pos",
    "geom_rbound",
    "geom_aabb",
    "geom_friction",
    "actuator_forcerange",
    "body_mass",
    "body_inertia",
)


def with_env(model: mjx.Model, env: EnvParams | float, task: Task) -> mjx.Model:
    """The model with every field of ``env`` applied (absolute, from the task's base values)."""
    env = EnvParams.of(env)
    ids = task._ids
    model = with_box_height(model, env.box_height, task)
    dtype = model.geom_friction.dtype
    friction = jnp.asarray(ids["friction"], dtype) * jnp.asarray(env.friction_scale, dtype)
    geom_friction = model.geom_friction.at[jnp.array([ids["floor"], ids["box"]]), 0].set(friction)
    forcerange = jnp.asarray(ids["forcerange"], dtype) * jnp.asarray(env.force_scale, dtype)
    # The derived constants (subtree masses, invweight0) stay the base model's, as they do when the
    # C model's body_mass is edited in place: both backends then simulate the same system.
    torso, mass_scale = ids["torso_body"], jnp.asarray(env.mass_scale, dtype)
    body_mass = model.body_mass.at[torso].set(ids["torso_mass"] * mass_scale)
    body_inertia = model.body_inertia.at[torso].set(jnp.asarray(ids["torso_inertia"], dtype) * mass_scale)
    return model.replace(
        geom_friction=geom_friction,
        actuator_forcerange=forcerange,
        body_mass=body_mass,
        body_inertia=body_inertia,
    )


def apply_env_host(model: mujoco.MjModel, env: EnvParams, task: Task) -> None:
    """:func:`with_env` for a C ``MjModel``, in place (for the native backend)."""
    ids = task._ids
    h = float(np.clip(env.box_height, 0.0, task.max_box_height))
    half = max(h, C.MIN_BOX_THICKNESS) / 2
    model.geom_size[ids["box"], 2] = half
    model.geom_pos[ids["box"], 2] = h - half
    model.geom_rbound[ids["box"]] = np.linalg.norm(model.geom_size[ids["box"]])
    model.geom_aabb[ids["box"], 3:] = model.geom_size[ids["box"]]
    model.geom_friction[[ids["floor"], ids["box"]], 0] = ids["friction"] * float(env.friction_scale)
    model.actuator_forcerange[:] = ids["forcerange"] * float(env.force_scale)
    model.body_mass[ids["torso_body"]] = ids["torso_mass"] * float(env.mass_scale)
    model.body_inertia[ids["torso_body"]] = ids["torso_inertia"] * float(env.mass_scale)


def with_solver(task: Task, iterations: int | None = None, ls_iterations: int | None = None) -> Task:
    """A copy of ``task`` whose models use other constraint-solver iteration counts.

    The same ``task`` and counts give the same copy, so fitnesses built from them share its
    host state (the native backend's thread pool, the cached models).
    """
    key = (id(task), iterations, ls_iterations)
    hit = _solver_copies.get(key)
    if hit is None or hit[0] is not task:
        hit = (task, dataclasses.replace(task, solver=(iterations, ls_iterations)))
        _solver_copies[key] = hit  # holds ``task`` too, so its id is not reused while cached
    return hit[1]


_solver_copies: dict[tuple[int, int | None, int | None], tuple[Task, Task]] = {}


def action_map(task: Task) -> str:
    """``"independent"`` when every actuator has its own action dimension, else ``"mirrored"``."""
    independent = task.action_dim == len(task.joint_names) and np.array_equal(
        task.mirror, np.eye(task.action_dim)
    )
    return "independent" if independent else "mirrored"


def with_action_map(task: Task, name: str) -> tuple[Task, np.ndarray]:
    """``task`` searched through another action map, and the matrix that carries its knots there.

    Args:
      task: a registered task (its own map is ``"mirrored"``).
      name: one of :data:`ACTION_MAPS`. ``"mirrored"`` returns ``task`` itself;
        ``"independent"`` a copy whose action is one offset per actuator
        (``action_dim = nu``, ``mirror`` the identity; same ``action_scale``).

    Returns:
      ``(task', lift)``: ``lift`` ``(action_dim', action_dim)`` maps the
      original task's knots to knots of ``task'`` that give the same controls
      (``knots' = knots @ lift.T``; the RBF interpolation is linear, so the
      interpolated controls agree too). The same ``task`` and name give the
      same copy, so fitnesses built from it share its host state.
    """
    if name not in ACTION_MAPS:
        raise ValueError(f"unknown action map {name!r}; valid: {', '.join(ACTION_MAPS)}")
    if name == "mirrored" or action_map(task) == "independent":
        return task, np.eye(task.action_dim)
    key = (id(task), name)
    hit = _action_map_copies.get(key)
    if hit is None or hit[0] is not task:
        nu = len(task.joint_names)
        hit = (task, dataclasses.replace(task, action_dim=nu, mirror=np.eye(nu)))
        _action_map_copies[key] = hit  # holds ``task`` too, so its id is not reused while cached
    return hit[1], np.asarray(task.mirror, np.float64)


_action_map_copies: dict[tuple[int, str], tuple[Task, Task]] = {}


def match_knots(task: Task, knots: list[np.ndarray]) -> tuple[Task, list[np.ndarray]]:
    """One action map for knots of either of ``task``'s maps, e.g. a run folder's of unknown map.

    Knots whose last axis is ``task.action_dim`` fit ``task``; knots of width
    ``nu`` (the independent map's) need the independent copy. When any do, the
    copy is returned and the others are carried to it exactly (:func:`with_action_map`).

    Args:
      task: a task in its own map.
      knots: arrays ``(..., N, width)``.

    Returns:
      ``(task', knots')``.

    Raises:
      ValueError: a width that is neither map's.
    """
    nu = len(task.joint_names)
    widths = {np.shape(k)[-1] if np.ndim(k) else None for k in knots}
    bad = sorted(str(w) for w in widths - {task.action_dim, nu})
    if bad:
        raise ValueError(
            f"knots of {task.name} must have {task.action_dim} (mirrored) or {nu} (independent) "
            f"columns, got {', '.join(bad)}"
        )
    if nu == task.action_dim or nu not in widths:
        return task, list(knots)
    independent, lift = with_action_map(task, "independent")
    return independent, [
        k if np.shape(k)[-1] == nu else np.asarray(k) @ lift.T.astype(np.asarray(k).dtype) for k in knots
    ]


@functools.cache
def _load_model(path: str, solver: tuple[int | None, int | None] = (None, None)) -> mujoco.MjModel:
    model = mujoco.MjModel.from_xml_path(path)
    if solver[0] is not None:
        model.opt.iterations = solver[0]
    if solver[1] is not None:
        model.opt.ls_iterations = solver[1]
    return model


@functools.cache
def _put_model(path: str, solver: tuple[int | None, int | None] = (None, None)) -> mjx.Model:
    # Concrete arrays even when first asked for inside a trace: the cache must never hold tracers.
    with jax.ensure_compile_time_eval():
        return mjx.put_model(_load_model(path, solver))


def _laikago_mirror() -> np.ndarray:
    # Action: (front hip, thigh, calf, rear hip, thigh, calf). Left legs take it as is;
    # right legs mirror it, which flips the sign of the hip (ab/adduction) only.
    mirror = np.zeros((12, 6))
    for leg_index, leg in enumerate(C.LAIKAGO_LEGS):
        front = leg[0] == "F"
        right = leg[1] == "R"
        for part in range(3):
            sign = -1.0 if (right and part == 0) else 1.0
            mirror[3 * leg_index + part, (0 if front else 3) + part] = sign
    return mirror


def _build_registry() -> dict[str, Task]:
    models = C.models_dir()
    laikago = Task(
        name="laikago_jump",
        scene=models / "laikago" / "scene.xml",
        body="free",
        duration=4.0,
        control_dt=0.002,
        goal_position=(1.45, 0.0, 0.48),
        success_radius=0.25,
        upright_angle=np.deg2rad(30.0),
        clearance=0.30,
        heights=tuple(np.round(np.linspace(0.0, 0.40, 9), 4).tolist()),
        max_box_height=0.60,
        action_dim=6,
        action_scale=1.0,
        mirror=_laikago_mirror(),
        joint_names=C.LAIKAGO_JOINTS,
        body_geoms=C.LAIKAGO_BODY_GEOMS,
    )
    cheetah = Task(
        name="half_cheetah_jump",
        scene=models / "half_cheetah" / "scene.xml",
        body="planar",
        duration=3.0,
        control_dt=0.005,
        goal_position=(2.6, 0.571),
        success_radius=0.30,
        upright_angle=np.deg2rad(30.0),
        clearance=0.50,
        heights=tuple(np.round(np.linspace(0.0, 0.60, 13), 4).tolist()),
        max_box_height=0.80,
        action_dim=6,
        action_scale=1.0,
        mirror=np.eye(6),
        joint_names=C.CHEETAH_JOINTS,
        body_geoms=C.CHEETAH_BODY_GEOMS,
    )
    return {t.name: t for t in (laikago, cheetah)}


@functools.cache
def _registry() -> dict[str, Task]:
    return _build_registry()


def names() -> tuple[str, ...]:
    """Registered task names."""
    return tuple(_registry())


def get(name: str) -> Task:
    """The task called ``name``; raises ``ValueError`` listing the valid names."""
    registry = _registry()
    if name not in registry:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(registry)}")
    return registry[name]
