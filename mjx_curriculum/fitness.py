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
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh

from mjx_curriculum import _native, _warp, rbf, robust, sharding
from mjx_curriculum import tasks as tasks_lib
from mjx_curriculum._mjx import mjx
from mjx_curriculum.options import BACKENDS, FitnessOptions
from mjx_curriculum.tasks import EnvParams, Task

__all__ = [
    "COST_CAP",
    "DIVERGED_UTILITY",
    "END_BOX_MARGIN",
    "EpisodeMetrics",
    "Fitness",
    "FitnessOptions",
    "Metrics",
    "default_backend",
    "make_fitness",
]

COST_CAP = 1.0e4
DIVERGED_UTILITY = -1.0e10
# FitnessOptions.end_box_penalty charges for ending closer to the box than this, m: a clear margin
# that a foot just above the box's top (which the test counts as touching within 1 mm) still pays for.
END_BOX_MARGIN = 0.05


class Metrics(NamedTuple):
    """Per-member diagnostics, each of leading shape ``(pop,)``.

    ``final_position`` is the torso position (3 numbers, or x and z planar), m;
    ``min_uprightness`` the lowest cos of the torso's tilt over the episode;
    ``end_speed`` the largest torso speed over the end window
    (``task.settle_time``), m/s; ``body_contact_time`` how long the torso
    body's geoms (``task.body_geoms``) touched the box, s (control steps within
    ``tasks.BODY_CONTACT_GAP`` of it: ``Task.body_box_gap``); ``end_box_gap``
    the final state's smallest gap between the box and any part of the robot,
    m (``Task.robot_box_gap``: infinite on flat ground and for a diverged
    rollout; the success test uses it with ``task.end_off_box``);
    ``trajectory`` is ``(pop, frames, nq)`` qpos when requested, else ``None``;
    ``controls``, with it, ``(pop, steps, nu)`` the actuator controls the rollout
    applied at each control step (rad for the position servos; a member with
    non-finite knots holds the home pose), the same bits that produced
    ``trajectory``: on the native backend, :func:`mjx_curriculum.check.replay_controls`
    of them repeats ``trajectory`` exactly in C MuJoCo.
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
    min_uprightness: jax.Array
    end_speed: jax.Array
    body_contact_time: jax.Array
    trajectory: jax.Array | None = None
    controls: jax.Array | None = None
    end_box_gap: jax.Array | None = None


class EpisodeMetrics(NamedTuple):
    """Each member over R perturbed episodes (``Fitness.episode_metrics``).

    ``score`` ``(pop,)`` is the robust utility the search sees; ``utility``,
    ``success`` and ``diverged`` are ``(R, pop)``; ``success_rate`` ``(pop,)`` the
    fraction of episodes that pass the task's test; ``envs`` the R environments
    (an ``EnvParams`` of ``(R,)`` leaves). With ``robust_gate`` also the nominal
    episode's ``nominal_utility`` and ``nominal_success`` ``(pop,)``, and
    ``score`` is gated on the latter (``mjx_curriculum.robust.gate``); None
    otherwise.
    """

    score: jax.Array
    utility: jax.Array
    success: jax.Array
    success_rate: jax.Array
    diverged: jax.Array
    envs: EnvParams
    nominal_utility: jax.Array | None = None
    nominal_success: jax.Array | None = None


class _Acc(NamedTuple):
    """Running sums over one rollout (per member)."""

    cost: jax.Array
    max_height: jax.Array
    max_speed: jax.Array
    bad: jax.Array
    min_up: jax.Array  # lowest uprightness over the episode
    prev_pos: jax.Array  # torso position at the previous control step
    end_speed: jax.Array  # largest torso speed over the end window
    window_ok: jax.Array  # every end-window state at the goal
    body_contact: jax.Array  # control steps with the torso body's geoms on the box (int32)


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
        # The options override a task's own solver (tasks.with_solver), which overrides the scene's.
        iterations = task.solver[0] if options.iterations is None else options.iterations
        ls_iterations = task.solver[1] if options.ls_iterations is None else options.ls_iterations
        if iterations is None and backend == "native":
            iterations = options.native_iterations
        if (iterations, ls_iterations) != task.solver:
            task = tasks_lib.with_solver(task, iterations, ls_iterations)
        self.task = task
        self.basis = basis
        self.backend = backend
        self.options = options
        self._warp = backend == "mjx" and options.mjx_impl == "warp"
        if self._warp:
            _warp.check_available()
        # Weight of each state 0..num_steps in the sum.
        weights = np.zeros(task.num_steps + 1, np.float32)
        if options.sample == "knots":
            np.add.at(weights, np.clip(basis.knot_steps, 0, task.num_steps), 1.0)
        else:
            weights[1:] = 1.0
        weights[-1] += options.final_weight
        window = np.zeros(task.num_steps + 1, bool)
        window[task.num_steps - task.settle_steps :] = True
        weights[window] += options.settle_weight / window.sum()
        self._weights = weights
        self._window = window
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

    def __call__(
        self, knots: jax.Array, env: EnvParams | float | jax.Array = 0.0, key: jax.Array | None = None
    ) -> jax.Array:
        """Utility ``(pop,)`` of each member's knots ``(pop, N, action_dim)`` in ``env``.

        ``env`` is a box height in m (a scalar, may be traced) or an
        :class:`~mjx_curriculum.tasks.EnvParams`. With perturbed episodes
        (``options.episodes`` > 1 or a noise scale > 0) the utility is the
        robust score of :meth:`episode_metrics`, drawn from ``key`` (default
        ``PRNGKey(0)``); the nominal fitness ignores ``key``.
        """
        if robust.is_nominal(self.options):
            return self.metrics(knots, env).utility
        return self.episode_metrics(knots, env, key).score

    def metrics(
        self,
        knots: jax.Array,
        env: EnvParams | float | jax.Array = 0.0,
        trajectory: bool = False,
        stride: int = 1,
    ) -> Metrics:
        """Utility and diagnostics of the nominal episode.

        With ``trajectory=True`` also qpos every ``stride`` control steps and the
        controls applied (``Metrics.trajectory``, ``Metrics.controls``): the states
        and inputs of this very evaluation. Render and replay from these, not from
        controls decoded again elsewhere: a control that differs in its last bit can
        end a chaotic jump somewhere else (docs/fitness.md).
        """
        env = EnvParams.of(env)
        self.task.check_env(env)
        if not (isinstance(stride, int) and stride >= 1):
            raise ValueError(f"stride must be an integer >= 1, got {stride!r}")
        ctrl, bad_knots, mesh, pop = self._controls(knots)
        acc, final_qpos, traj = self._rollout(ctrl, env, trajectory, stride)
        metrics = self._finish(acc._replace(bad=acc.bad | bad_knots), final_qpos, traj, env.box_height)
        if trajectory:
            metrics = metrics._replace(controls=ctrl)
        if mesh is not None:
            metrics = jax.tree.map(lambda x: sharding.shard_population(x, mesh)[:pop], metrics)
        return metrics

    def episode_metrics(
        self, knots: jax.Array, env: EnvParams | float | jax.Array = 0.0, key: jax.Array | None = None
    ) -> EpisodeMetrics:
        """Every member in the R perturbed environments drawn from ``key`` (``mjx_curriculum.robust``).

        The R episodes run in one call: vmapped on MJX, one C rollout of the
        population per episode on the native backend.
        """
        env = EnvParams.of(env)
        self.task.check_env(env)
        key = jax.random.PRNGKey(0) if key is None else key
        envs = robust.episode_envs(key, env, self.options, self.task.max_box_height)
        gated = self.options.robust_gate
        # The gate's nominal episode goes first, in the same batch of episodes.
        run_envs = envs
        if gated:
            nominal = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32)[None], env)
            run_envs = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), nominal, envs)
        ctrl, bad_knots, mesh, pop = self._controls(knots)

        def episode(e: EnvParams) -> Metrics:
            acc, final_qpos, _ = self._rollout(ctrl, e, False, 1)
            return self._finish(acc._replace(bad=acc.bad | bad_knots), final_qpos, None, e.box_height)

        if self.backend == "mjx":
            per = jax.vmap(episode)(run_envs)
        else:  # one host callback per episode, each the whole population on every core
            count = robust.rollouts_per_member(self.options)
            runs = [episode(jax.tree.map(lambda x, r=r: x[r], run_envs)) for r in range(count)]
            per = jax.tree.map(lambda *xs: jnp.stack(xs), *runs)
        utility, success, diverged = per.utility, per.success, per.diverged
        if mesh is not None:
            utility, success, diverged = (x[:, :pop] for x in (utility, success, diverged))
        nominal_utility = nominal_success = None
        if gated:
            nominal_utility, nominal_success = utility[0], success[0]
            utility, success, diverged = utility[1:], success[1:], diverged[1:]
        score = robust.aggregate(utility, self.options)
        if gated:
            score = robust.gate(score, nominal_utility, nominal_success)
        return EpisodeMetrics(
            score=score,
            utility=utility,
            success=success,
            success_rate=jnp.mean(success.astype(jnp.float32), axis=0),
            diverged=diverged,
            envs=envs,
            nominal_utility=nominal_utility,
            nominal_success=nominal_success,
        )

    def _active_mesh(self) -> Mesh | None:
        """The mesh the MJX population is sharded over: the given one, else every device if several."""
        if self.backend != "mjx" or self._warp:
            return None  # the native rollout runs on host threads; Warp's on one device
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

    def _controls(self, knots) -> tuple[jax.Array, jax.Array, Mesh | None, int]:
        """Controls ``(pop', steps, nu)`` (padded to the mesh), the non-finite-knots flag, mesh and pop."""
        knots = self._check_knots(knots)
        pop = knots.shape[0]
        mesh = self._active_mesh()
        if mesh is not None:
            knots, pop = sharding.pad_population(knots, mesh.shape[sharding.POP_AXIS])
            knots = sharding.shard_population(knots, mesh)
        # Non-finite knots make a member diverged on both backends (C MuJoCo would
        # otherwise zero a bad ctrl and carry on); its controls become the home pose.
        bad_knots = ~jnp.all(jnp.isfinite(knots), axis=(1, 2))
        if self.backend == "native":
            # One member at a time through the same compiled body: a member's controls are then the
            # same bits whatever the population (a batched product rounds differently per shape, by
            # up to 1.2e-7 rad, enough to end a chaotic jump elsewhere: benchmarks/NOTES.md item 24).
            ctrl = jax.lax.map(lambda k: self.task.action_to_ctrl(rbf.decode(self.basis, k)), knots)
        else:
            ctrl = self.task.action_to_ctrl(rbf.decode(self.basis, knots))
        home = jnp.asarray(self.task.home_ctrl, ctrl.dtype)
        return jnp.where(bad_knots[:, None, None], home, ctrl), bad_knots, mesh, pop

    def _rollout(self, ctrl, env, trajectory, stride):
        if self.backend == "mjx":
            return self._rollout_mjx(ctrl, env, trajectory, stride)
        return self._rollout_native(ctrl, env, trajectory, stride)

    def _state_stats(
        self, qpos: jax.Array, speed: jax.Array
    ) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
        """Per-state cost ``||x - g||``, torso height, speed, and non-finite flag."""
        task, opt = self.task, self.options
        bad = ~jnp.all(jnp.isfinite(qpos), -1) | ~jnp.isfinite(speed) | (speed > opt.max_qvel)
        # Masked states are computed from a safe stand-in: a non-finite state would otherwise put
        # NaN into the gradient through the masked branch.
        qpos = jnp.where(bad[..., None], jnp.asarray(task.home_qpos, qpos.dtype), qpos)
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
        cost = jnp.where(bad, 0.0, jnp.minimum(jnp.sqrt(jnp.maximum(sq, 0.0)), COST_CAP))
        height = jnp.where(bad, -jnp.inf, task.torso_position(qpos)[..., -1])
        return cost, height, jnp.where(bad, 0.0, speed), bad

    def _update(
        self,
        acc: _Acc,
        qpos: jax.Array,
        speed: jax.Array,
        weight: jax.Array,
        window: jax.Array,
        box_height: jax.Array,
    ) -> _Acc:
        task = self.task
        cost, height, speed, bad = self._state_stats(qpos, speed)
        # The torso speed is a diagnostic, not part of the utility: no gradient (a norm has none at
        # zero motion).
        pos = task.torso_position(jnp.where(bad[..., None], 0.0, jax.lax.stop_gradient(qpos)))
        torso_speed = jnp.linalg.norm(pos - acc.prev_pos, axis=-1) / task.control_dt
        gap = task.body_box_gap(jax.lax.stop_gradient(qpos), box_height)
        touching = ~bad & (gap <= tasks_lib.BODY_CONTACT_GAP)
        return _Acc(
            cost=acc.cost + weight * cost,
            max_height=jnp.maximum(acc.max_height, height),
            max_speed=jnp.maximum(acc.max_speed, speed),
            bad=acc.bad | bad,
            min_up=jnp.minimum(
                acc.min_up,
                jnp.where(bad, 1.0, task.uprightness(jnp.where(bad[..., None], task.home_qpos, qpos))),
            ),
            prev_pos=pos,
            end_speed=jnp.where(window, jnp.maximum(acc.end_speed, torso_speed), acc.end_speed),
            window_ok=acc.window_ok & (~window | task.at_goal(qpos)),
            body_contact=acc.body_contact + touching.astype(jnp.int32),
        )

    def _initial_acc(self, batch: int, box_height: jax.Array) -> _Acc:
        qpos0 = jnp.broadcast_to(
            jnp.asarray(self.task.home_qpos, jnp.float32), (batch, self.task.mj_model.nq)
        )
        zero = jnp.zeros((batch,), jnp.float32)
        acc = _Acc(
            cost=zero,
            max_height=zero - jnp.inf,
            max_speed=zero,
            bad=jnp.zeros((batch,), bool),
            min_up=zero + 1.0,
            prev_pos=self.task.torso_position(qpos0),
            end_speed=zero,
            window_ok=jnp.ones((batch,), bool),
            body_contact=jnp.zeros((batch,), jnp.int32),
        )
        return self._update(acc, qpos0, zero, self._weights[0], self._window[0], box_height)

    def _rollout_mjx(self, ctrl, env, trajectory, stride):
        if self._warp:
            return self._rollout_warp(ctrl, env, trajectory, stride)
        task = self.task
        model = tasks_lib.with_env(task.mjx_model, env, task)
        data0 = mjx.make_data(model).replace(
            qpos=jnp.asarray(task.home_qpos, jnp.float32), ctrl=jnp.asarray(task.home_ctrl, jnp.float32)
        )
        inputs = (
            jnp.asarray(self._weights[1:]),
            jnp.asarray(self._window[1:]),
            jnp.arange(task.num_steps),
        )
        sub = task.n_substeps
        cut_every = self.options.gradient_window

        def member(ctrl_seq, acc0):
            def physics(data):
                if sub == 1:
                    return mjx.step(model, data)
                return jax.lax.fori_loop(0, sub, lambda _, d: mjx.step(model, d), data)

            def step(carry, inputs):
                data, acc = carry
                u, w, win, i = inputs
                if cut_every is not None:  # truncated backpropagation: no gradient into earlier windows
                    frozen = jax.lax.stop_gradient(data)
                    data = jax.tree.map(lambda f, d: jnp.where(i % cut_every == 0, f, d), frozen, data)
                data = physics(data.replace(ctrl=u))
                speed = jnp.max(jnp.abs(data.qvel))
                acc = self._update(acc, data.qpos, speed, w, win, env.box_height)
                return (data, acc), (data.qpos if trajectory else None)

            (data, acc), traj = jax.lax.scan(
                step, (data0, acc0), (ctrl_seq, *inputs), unroll=self.options.unroll
            )
            return acc, data.qpos, traj

        acc0 = jax.tree.map(lambda x: x[0], self._initial_acc(1, env.box_height))
        acc, final_qpos, traj = jax.vmap(member, in_axes=(0, None))(ctrl, acc0)
        if trajectory:
            traj = self._with_initial(traj, stride)
        return acc, final_qpos, traj

    @property
    def warp_chunk(self) -> int:
        """Control steps per call into Warp: the largest divisor of the episode's steps <= ``options.warp_chunk``."""
        n = self.task.num_steps
        return max(k for k in range(1, min(n, self.options.warp_chunk) + 1) if n % k == 0)

    def _rollout_warp(self, ctrl, env, trajectory, stride):
        task = self.task
        model = tasks_lib.with_env(_warp.model(task.mj_model), env, task)
        # Contact room for every world of the call: the R episodes are vmapped around this (a
        # caller's own vmap around the fitness is not counted: Warp would report an overflow).
        data0 = _warp.data(task.mj_model, ctrl.shape[0] * robust.rollouts_per_member(self.options))
        data0 = _warp.with_static_geoms(
            model,
            data0.replace(
                qpos=jnp.asarray(task.home_qpos, jnp.float32), ctrl=jnp.asarray(task.home_ctrl, jnp.float32)
            ),
        )
        k = self.warp_chunk
        chunks = task.num_steps // k
        inputs = (
            jnp.asarray(self._weights[1:]).reshape(chunks, k),
            jnp.asarray(self._window[1:]).reshape(chunks, k),
        )
        # Warp reads a batched model field at world % its batch size, and flattens any vmap around
        # this one (the R episodes', a caller's) with the members' into one world index (outer * pop
        # + member): each member then needs its own copy of the fields env edits.
        edited = {
            f: jnp.broadcast_to(getattr(model, f), (ctrl.shape[0], *getattr(model, f).shape))
            for f in tasks_lib.ENV_MODEL_FIELDS
        }

        def member(ctrl_seq, acc0, edited):
            m = model.replace(**edited)

            def update(acc, inputs):
                qpos, qvel, w, win = inputs
                return self._update(acc, qpos, jnp.max(jnp.abs(qvel)), w, win, env.box_height), None

            def chunk(carry, inputs):
                # K control steps in one call into Warp, then the K states scored here.
                data, acc = carry
                u, w, win = inputs
                data, qpos, qvel = _warp.steps(m, data, u, task.n_substeps)
                acc, _ = jax.lax.scan(update, acc, (qpos, qvel, w, win), unroll=self.options.unroll)
                return (data, acc), (qpos if trajectory else None)

            (data, acc), traj = jax.lax.scan(chunk, (data0, acc0), (ctrl_seq.reshape(chunks, k, -1), *inputs))
            return acc, data.qpos, (None if traj is None else traj.reshape(task.num_steps, -1))

        acc0 = jax.tree.map(lambda x: x[0], self._initial_acc(1, env.box_height))
        acc, final_qpos, traj = jax.vmap(member, in_axes=(0, None, 0))(ctrl, acc0, edited)
        if trajectory:
            traj = self._with_initial(traj, stride)
        return acc, final_qpos, traj

    def _rollout_native(self, ctrl, env, trajectory, stride):
        qpos, speed = _native.rollout(self.task, ctrl, env)

        def step(acc, inputs):
            return self._update(acc, *inputs, env.box_height), None

        acc, _ = jax.lax.scan(
            step,
            self._initial_acc(ctrl.shape[0], env.box_height),
            (
                jnp.swapaxes(qpos, 0, 1),
                jnp.swapaxes(speed, 0, 1),
                jnp.asarray(self._weights[1:]),
                jnp.asarray(self._window[1:]),
            ),
        )
        traj = self._with_initial(qpos, stride) if trajectory else None
        return acc, qpos[:, -1], traj

    def _with_initial(self, traj: jax.Array, stride: int) -> jax.Array:
        """Prepend the initial state and keep every ``stride``-th state: ``(pop, frames, nq)``."""
        qpos0 = jnp.broadcast_to(
            jnp.asarray(self.task.home_qpos, traj.dtype), (traj.shape[0], 1, traj.shape[2])
        )
        return jnp.concatenate([qpos0, traj], axis=1)[:, ::stride]

    def _finish(self, acc: _Acc, final_qpos: jax.Array, traj, box_height: jax.Array) -> Metrics:
        task = self.task
        diverged = acc.bad
        over = jnp.maximum(np.cos(task.max_tilt) - acc.min_up, 0.0)
        too_fast = jnp.maximum(acc.end_speed - task.settle_speed, 0.0)
        contact_time = acc.body_contact.astype(jnp.float32) * task.control_dt
        safe_qpos = jnp.where(jnp.isfinite(final_qpos), final_qpos, 0.0)
        end_gap = jnp.where(
            diverged, jnp.inf, task.robot_box_gap(jax.lax.stop_gradient(safe_qpos), box_height)
        )
        penalties = (
            self.options.tilt_penalty * over
            + self.options.speed_penalty * too_fast
            + self.options.contact_penalty * contact_time
        )
        if self.options.end_box_penalty > 0:  # a Python branch: without it the utility is as before
            penalties = penalties + self.options.end_box_penalty * jnp.maximum(END_BOX_MARGIN - end_gap, 0.0)
        utility = jnp.where(diverged, DIVERGED_UTILITY, -acc.cost - penalties)
        position = task.torso_position(safe_qpos)
        distance = jnp.linalg.norm(position - jnp.asarray(task.goal_position, jnp.float32), axis=-1)
        return Metrics(
            utility=utility,
            final_position=position,
            goal_distance=jnp.where(diverged, jnp.inf, distance),
            uprightness=task.uprightness(safe_qpos),
            success=task.is_success(
                safe_qpos, acc.min_up, acc.end_speed, acc.window_ok, contact_time, end_gap
            )
            & ~diverged,
            max_height=acc.max_height,
            max_speed=acc.max_speed,
            diverged=diverged,
            final_qpos=safe_qpos,
            min_uprightness=acc.min_up,
            end_speed=acc.end_speed,
            body_contact_time=contact_time,
            trajectory=traj,
            end_box_gap=end_gap,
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
      backend: ``"mjx"`` (jitted, vmapped MJX; differentiable with its JAX
        implementation, ``options.mjx_impl``), ``"native"``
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
