"""The population fitness: knots -> controls -> rollout -> the paper's utility.

``make_fitness(task)`` returns a :class:`Fitness`, a pure callable
``fitness(knots, env) -> utility`` with ``knots`` of shape ``(pop, N, action_dim)``
and ``utility`` of shape ``(pop,)``. It is jittable and composes with ``vmap``,
``lax.scan`` and (MJX backend) ``jax.grad``. It never jits for the caller.

Utility (paper, section II): ``J = -sum_t ||x_t - g||`` where ``x_t`` is the
robot's configuration (Laikago: torso position, orientation quaternion and 12
joint angles, the paper's 19 numbers; cheetah: torso x, z, the pitch as
(cos, sin) and 6 joints) and ``g`` the goal: torso at the goal beyond the box,
upright, joints at home. The quaternion error is ``min(|q - g|, |q + g|)``
because ``q`` and ``-q`` are one orientation. By default ``x_t`` is sampled at
the N knot times (the paper's ``t = 1..N``); ``sample="every_step"`` sums over
every control step instead.

Divergence never poisons the search: a rollout whose state turns non-finite or
whose |qvel| exceeds ``max_qvel`` gets ``DIVERGED_UTILITY`` (finite, below any
valid utility, since each valid per-state cost is capped at ``COST_CAP``).
"""

from __future__ import annotations

import dataclasses
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from mujoco import mjx

from mjx_curriculum import _native, rbf, sharding
from mjx_curriculum import tasks as tasks_lib
from mjx_curriculum.tasks import EnvParams, Task

__all__ = [
    "COST_CAP",
    "DIVERGED_UTILITY",
    "Fitness",
    "FitnessOptions",
    "Metrics",
    "default_backend",
    "make_fitness",
]

COST_CAP = 1.0e4
DIVERGED_UTILITY = -1.0e10
BACKENDS = ("auto", "mjx", "native")


@dataclasses.dataclass(frozen=True)
class FitnessOptions:
    """How the utility is computed.

    Attributes:
      sample: ``"knots"`` (default, the paper: the state at each of the N knot
        times, nearest control step) or ``"every_step"`` (every control step).
      position_weight: weight of the torso position error.
      orientation_weight: weight of the orientation error.
      joint_weight: weight of the joint-angle error. All weights default to 1:
        the plain norm of the paper's state error.
      max_qvel: a rollout with any |qvel| above this (m/s or rad/s) is diverged.
      iterations: override the model's constraint-solver iterations (both
        backends). ``jax.grad`` through MJX needs ``iterations=1``: MJX's solver
        loop is a ``while_loop`` otherwise, which reverse mode cannot differentiate.
      ls_iterations: override the model's line-search iterations.
      unroll: physics steps per iteration of the MJX time scan (``lax.scan``'s
        ``unroll``); changes speed only, never the result's values beyond
        float rounding.
    """

    sample: Literal["knots", "every_step"] = "knots"
    position_weight: float = 1.0
    orientation_weight: float = 1.0
    joint_weight: float = 1.0
    max_qvel: float = 200.0
    iterations: int | None = None
    ls_iterations: int | None = None
    unroll: int = 1

    def __post_init__(self):
        if self.sample not in ("knots", "every_step"):
            raise ValueError(f"sample must be 'knots' or 'every_step', got {self.sample!r}")
        for name in ("position_weight", "orientation_weight", "joint_weight"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if not self.max_qvel > 0:
            raise ValueError(f"max_qvel must be > 0, got {self.max_qvel}")
        for name in ("iterations", "ls_iterations"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise ValueError(f"{name} must be an integer >= 1 or None, got {value!r}")
        if not isinstance(self.unroll, int) or self.unroll < 1:
            raise ValueError(f"unroll must be an integer >= 1, got {self.unroll!r}")


class Metrics(NamedTuple):
    """Per-member diagnostics, each of leading shape ``(pop,)``.

    ``final_position`` is the torso position (3 numbers, or x and z planar), m;
    ``trajectory`` is ``(pop, frames, nq)`` qpos when requested, else ``None``.
    """

    utility: jax.Array
    final_position: jax.Array
    goal_distance: jax.Array
    uprightness: jax.Array
    success: jax.Array
    max_height: jax.Array
    max_speed: jax.Array
    diverged: jax.Array
    final_qpos: jax.Array
    trajectory: jax.Array | None = None


class _Acc(NamedTuple):
    """Running sums over one rollout (per member)."""

    cost: jax.Array
    max_height: jax.Array
    max_speed: jax.Array
    bad: jax.Array


def default_backend() -> str:
    """``"mjx"`` when JAX's default device is a GPU or TPU, else ``"native"``."""
    return "mjx" if jax.default_backend() in ("gpu", "cuda", "rocm", "tpu") else "native"


class Fitness:
    """A population fitness for one task (see the module docstring).

    Attributes:
      task: the :class:`~mjx_curriculum.tasks.Task`.
      basis: the :class:`~mjx_curriculum.rbf.RBFBasis` (N knots over T).
      backend: ``"mjx"`` or ``"native"``, the one that runs.
      options: the :class:`FitnessOptions`.
    """

    def __init__(
        self, task: Task, basis: rbf.RBFBasis, backend: str, options: FitnessOptions, mesh: Mesh | None = None
    ):
        self.mesh = None if mesh is None else sharding.check_mesh(mesh)
        if options.iterations is not None or options.ls_iterations is not None:
            task = tasks_lib.with_solver(task, options.iterations, options.ls_iterations)
        self.task = task
        self.basis = basis
        self.backend = backend
        self.options = options
        # Weight of each state 0..num_steps in the sum.
        weights = np.zeros(task.num_steps + 1, np.float32)
        if options.sample == "knots":
            np.add.at(weights, np.clip(basis.knot_steps, 0, task.num_steps), 1.0)
        else:
            weights[1:] = 1.0
        self._weights = weights
        self._goal = np.concatenate(
            [np.asarray(task.goal_position), task.goal_orientation, task.home_joints]
        ).astype(np.float32)

    @property
    def num_points(self) -> int:
        return self.basis.num_points

    @property
    def action_dim(self) -> int:
        return self.task.action_dim

    @property
    def knot_shape(self) -> tuple[int, int]:
        """``(N, action_dim)``: one member's knots."""
        return (self.basis.num_points, self.task.action_dim)

    def __repr__(self) -> str:
        return (
            f"Fitness(task={self.task.name!r}, backend={self.backend!r}, "
            f"num_points={self.num_points}, num_steps={self.task.num_steps})"
        )

    def __call__(self, knots: jax.Array, env: EnvParams | float | jax.Array = 0.0) -> jax.Array:
        """Utility ``(pop,)`` of each member's knots ``(pop, N, action_dim)`` in ``env``.

        ``env`` is a box height in m (a scalar, may be traced) or an
        :class:`~mjx_curriculum.tasks.EnvParams`.
        """
        return self.metrics(knots, env).utility

    def metrics(
        self,
        knots: jax.Array,
        env: EnvParams | float | jax.Array = 0.0,
        trajectory: bool = False,
        stride: int = 1,
    ) -> Metrics:
        """Utility and diagnostics; with ``trajectory=True`` also qpos every ``stride`` steps."""
        knots = self._check_knots(knots)
        env = EnvParams.of(env)
        self.task.check_env(env)
        if not (isinstance(stride, int) and stride >= 1):
            raise ValueError(f"stride must be an integer >= 1, got {stride!r}")
        mesh = self._active_mesh()
        if mesh is not None:
            knots, pop = sharding.pad_population(knots, mesh.shape[sharding.POP_AXIS])
            knots = sharding.shard_population(knots, mesh)
        # Non-finite knots make a member diverged on both backends (C MuJoCo would
        # otherwise zero a bad ctrl and carry on); its controls become the home pose.
        bad_knots = ~jnp.all(jnp.isfinite(knots), axis=(1, 2))
        ctrl = self.task.action_to_ctrl(rbf.decode(self.basis, knots))
        home = jnp.asarray(self.task.home_ctrl, ctrl.dtype)
        ctrl = jnp.where(bad_knots[:, None, None], home, ctrl)
        if self.backend == "mjx":
            acc, final_qpos, traj = self._rollout_mjx(ctrl, env, trajectory, stride)
        else:
            acc, final_qpos, traj = self._rollout_native(ctrl, env, trajectory, stride)
        acc = acc._replace(bad=acc.bad | bad_knots)
        metrics = self._finish(acc, final_qpos, traj)
        if mesh is not None:
            metrics = jax.tree.map(lambda x: sharding.shard_population(x, mesh)[:pop], metrics)
        return metrics

    def _active_mesh(self) -> Mesh | None:
        """The mesh the MJX population is sharded over: the given one, else every device if several."""
        if self.backend != "mjx":
            return None  # the native rollout runs on host threads
        if self.mesh is not None:
            return self.mesh if self.mesh.size > 1 else None
        return sharding.population_mesh() if jax.device_count() > 1 else None

    # ---- internals -------------------------------------------------------------------------
    def _check_knots(self, knots) -> jax.Array:
        shape = getattr(knots, "shape", None)
        dtype = getattr(knots, "dtype", None)
        if shape is None or len(shape) != 3 or tuple(shape[1:]) != self.knot_shape:
            raise ValueError(
                f"knots must have shape (pop, {self.knot_shape[0]}, {self.knot_shape[1]}), got {shape}"
            )
        if not jnp.issubdtype(dtype, jnp.floating):
            raise ValueError(f"knots must be a floating-point array, got dtype {dtype}")
        return jnp.asarray(knots, jnp.float32)

    def _state_stats(
        self, qpos: jax.Array, speed: jax.Array
    ) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
        """Per-state cost ``||x - g||``, torso height, speed, and non-finite flag."""
        task, opt = self.task, self.options
        goal = jnp.asarray(self._goal)
        npos = len(task.goal_position)
        nori = len(task.goal_orientation)
        pos_err = task.torso_position(qpos) - goal[:npos]
        ori = task.orientation(qpos)
        ori_goal = goal[npos : npos + nori]
        ori_sq = jnp.sum(jnp.square(ori - ori_goal), -1)
        if task.body == "free":
            ori_sq = jnp.minimum(ori_sq, jnp.sum(jnp.square(ori + ori_goal), -1))
        joint_err = task.joints(qpos) - goal[npos + nori :]
        sq = (
            opt.position_weight**2 * jnp.sum(jnp.square(pos_err), -1)
            + opt.orientation_weight**2 * ori_sq
            + opt.joint_weight**2 * jnp.sum(jnp.square(joint_err), -1)
        )
        bad = ~jnp.all(jnp.isfinite(qpos), -1) | ~jnp.isfinite(speed) | (speed > opt.max_qvel)
        cost = jnp.where(bad, 0.0, jnp.minimum(jnp.sqrt(jnp.maximum(sq, 0.0)), COST_CAP))
        height = jnp.where(bad, -jnp.inf, task.torso_position(qpos)[..., -1])
        return cost, height, jnp.where(bad, 0.0, speed), bad

    def _update(self, acc: _Acc, qpos: jax.Array, speed: jax.Array, weight: jax.Array) -> _Acc:
        cost, height, speed, bad = self._state_stats(qpos, speed)
        return _Acc(
            cost=acc.cost + weight * cost,
            max_height=jnp.maximum(acc.max_height, height),
            max_speed=jnp.maximum(acc.max_speed, speed),
            bad=acc.bad | bad,
        )

    def _initial_acc(self, batch: int) -> _Acc:
        qpos0 = jnp.asarray(self.task.home_qpos, jnp.float32)
        zero = jnp.zeros((batch,), jnp.float32)
        acc = _Acc(cost=zero, max_height=zero - jnp.inf, max_speed=zero, bad=jnp.zeros((batch,), bool))
        return self._update(acc, jnp.broadcast_to(qpos0, (batch, qpos0.size)), zero, self._weights[0])

    def _rollout_mjx(self, ctrl, env, trajectory, stride):
        task = self.task
        model = tasks_lib.with_env(task.mjx_model, env, task)
        data0 = mjx.make_data(model).replace(
            qpos=jnp.asarray(task.home_qpos, jnp.float32), ctrl=jnp.asarray(task.home_ctrl, jnp.float32)
        )
        weights = jnp.asarray(self._weights[1:])
        sub = task.n_substeps

        def physics(data):
            if sub == 1:
                return mjx.step(model, data)
            return jax.lax.fori_loop(0, sub, lambda _, d: mjx.step(model, d), data)

        def member(ctrl_seq, acc0):
            def step(carry, inputs):
                data, acc = carry
                u, w = inputs
                data = physics(data.replace(ctrl=u))
                speed = jnp.max(jnp.abs(data.qvel))
                acc = self._update(acc, data.qpos, speed, w)
                return (data, acc), (data.qpos if trajectory else None)

            (data, acc), traj = jax.lax.scan(
                step, (data0, acc0), (ctrl_seq, weights), unroll=self.options.unroll
            )
            return acc, data.qpos, traj

        acc0 = jax.tree.map(lambda x: x[0], self._initial_acc(1))
        acc, final_qpos, traj = jax.vmap(member, in_axes=(0, None))(ctrl, acc0)
        if trajectory:
            traj = self._with_initial(traj, stride)
        return acc, final_qpos, traj

    def _rollout_native(self, ctrl, env, trajectory, stride):
        qpos, speed = _native.rollout(self.task, ctrl, env)
        weights = jnp.asarray(self._weights[1:])

        def step(acc, inputs):
            q, s, w = inputs
            return self._update(acc, q, s, w), None

        acc, _ = jax.lax.scan(
            step,
            self._initial_acc(ctrl.shape[0]),
            (jnp.swapaxes(qpos, 0, 1), jnp.swapaxes(speed, 0, 1), weights),
        )
        traj = self._with_initial(qpos, stride) if trajectory else None
        return acc, qpos[:, -1], traj

    def _with_initial(self, traj: jax.Array, stride: int) -> jax.Array:
        """Prepend the initial state and keep every ``stride``-th state: ``(pop, frames, nq)``."""
        qpos0 = jnp.broadcast_to(
            jnp.asarray(self.task.home_qpos, traj.dtype), (traj.shape[0], 1, traj.shape[2])
        )
        return jnp.concatenate([qpos0, traj], axis=1)[:, ::stride]

    def _finish(self, acc: _Acc, final_qpos: jax.Array, traj) -> Metrics:
        task = self.task
        diverged = acc.bad
        utility = jnp.where(diverged, DIVERGED_UTILITY, -acc.cost)
        safe_qpos = jnp.where(jnp.isfinite(final_qpos), final_qpos, 0.0)
        position = task.torso_position(safe_qpos)
        distance = jnp.linalg.norm(position - jnp.asarray(task.goal_position, jnp.float32), axis=-1)
        return Metrics(
            utility=utility,
            final_position=position,
            goal_distance=jnp.where(diverged, jnp.inf, distance),
            uprightness=task.uprightness(safe_qpos),
            success=task.is_success(safe_qpos) & ~diverged,
            max_height=acc.max_height,
            max_speed=acc.max_speed,
            diverged=diverged,
            final_qpos=safe_qpos,
            trajectory=traj,
        )


def make_fitness(
    task: Task | str,
    num_points: int = 20,
    backend: str = "auto",
    *,
    epsilon: float | None = None,
    options: FitnessOptions | None = None,
    mesh: Mesh | None = None,
    **option_fields,
) -> Fitness:
    """Build the population fitness for ``task``.

    Args:
      task: a :class:`~mjx_curriculum.tasks.Task` or its registry name.
      num_points: N, knots per action dimension.
      backend: ``"mjx"`` (jitted, vmapped MJX; differentiable), ``"native"``
        (MuJoCo's multi-threaded C rollout via ``jax.pure_callback``) or
        ``"auto"`` (MJX on a GPU/TPU, native on a CPU-only host). The chosen one
        is ``fitness.backend``.
      epsilon: RBF kernel width, s; default ``T / N``.
      options: a :class:`FitnessOptions`; or give its fields as keywords.
      mesh: a ``jax.sharding.Mesh`` with an axis ``"pop"`` over which the MJX
        population is sharded; default ``None``: every device when there are
        several, the one-device path otherwise. Populations that do not divide
        by the device count are padded (the padding never reaches the output).

    Returns:
      A :class:`Fitness`.
    """
    if isinstance(task, str):
        task = tasks_lib.get(task)
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid backends: {', '.join(BACKENDS)}")
    if options is not None and option_fields:
        raise ValueError("give either options= or option keywords, not both")
    if options is None:
        valid = {f.name for f in dataclasses.fields(FitnessOptions)}
        unknown = set(option_fields) - valid
        if unknown:
            raise ValueError(f"unknown fitness options {sorted(unknown)}; valid: {sorted(valid)}")
        options = FitnessOptions(**option_fields)
    if backend == "auto":
        backend = default_backend()
    basis = rbf.make_basis(num_points, task.duration, task.control_dt, epsilon)
    return Fitness(task, basis, backend, options, mesh)
