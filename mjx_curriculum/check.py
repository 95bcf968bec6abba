"""Does a found jump survive replay and perturbation?

An open-loop jump found in one deterministic simulation can be brittle: the
same controls replayed on another backend, or in a box a few millimetres
taller, can end somewhere else (docs/RESULTS.md). :func:`make_check` builds
the measurement that each stage's best (and the baseline's) gets when
``CurriculumConfig.check`` is set, whatever the search optimised:

- **replay**: the knots rolled out once more in MuJoCo's C engine in float64
  (the native backend), in the nominal environment. For a run scored by the
  native backend this repeats the stage's own evaluation; for an MJX run it
  is the question a user who opens the result in MuJoCo's viewer asks.
- **perturbed**: R episodes on the run's own backend, each in the nominal
  environment with the box height, friction and actuator force limits
  perturbed (uniform draws, ``mjx_curriculum.robust``). The draws come from
  ``CheckConfig.seed`` and the stage index only, not from the run's seed, so
  runs with different seeds or objectives are checked on the same episodes.

Both use the run's utility options and the task's success test.

:func:`touching_box` names the robot's geoms in contact with the box in one
state; the replay reports it for the rollout's last state
(``touching_box_at_end``): the success test times only the torso's contact, so
a jump that ends with a foot still on a low box passes it (docs/RESULTS.md).

:func:`replay_controls` is the replay for a viewer: the controls one
evaluation applied (``Fitness.metrics(..., trajectory=True).controls``) stepped
again through a plain float64 ``mj_step`` loop. For a native-backend
evaluation it repeats that evaluation's states exactly.

:func:`height_sweep` asks how far a jump's success reaches in box height: the
same knots on a row of boxes around the one they were found on, one batched
call. The curriculum's premise is that a stage's best is close to a solution of
the next, taller stage; this measures how close (docs/RESULTS.md).
:func:`knot_sweep` asks the same in the knots: how many Gaussian perturbations
of a jump's knots, at each of a few scales, still succeed on its own box. A
search can only widen a jump whose neighbours succeed too.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_curriculum import _native, robust
from mjx_curriculum import constants as C
from mjx_curriculum import fitness as fitness_lib
from mjx_curriculum import tasks as tasks_lib
from mjx_curriculum.options import NATIVE_ITERATIONS
from mjx_curriculum.tasks import EnvParams, Task

__all__ = ["CheckConfig", "height_sweep", "make_check", "replay_controls", "replay_options", "touching_box"]

# Keeps the check's draws apart from the search's (seed-derived) episode keys.
_KEY_SALT = 0x636865


@dataclasses.dataclass(frozen=True)
class CheckConfig:
    """How each stage's best is checked (``CurriculumConfig.check``).

    Attributes:
      episodes: R, perturbed episodes per check (0: no perturbed check).
      height_noise: box height perturbation, m (uniform in +-this).
      friction_noise: relative friction perturbation (uniform in +-this, < 1).
      force_noise: relative actuator force-limit perturbation (uniform in +-this, < 1).
      mass_noise: relative torso mass (and inertia) perturbation (uniform in +-this, < 1).
      replay: also replay the knots in C MuJoCo (float64) in the nominal environment.
      seed: the perturbed episodes' seed (independent of the run's seed).
    """

    episodes: int = 16
    height_noise: float = 0.01
    friction_noise: float = 0.05
    force_noise: float = 0.05
    mass_noise: float = 0.05
    replay: bool = True
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.episodes, int) or isinstance(self.episodes, bool) or self.episodes < 0:
            raise ValueError(f"check episodes must be an integer >= 0, got {self.episodes!r}")
        robust.validate_noise(self, prefix="check ")
        if not isinstance(self.seed, int):
            raise ValueError(f"check seed must be an integer, got {self.seed!r}")
        if self.episodes == 0 and not self.replay:
            raise ValueError("a check with episodes=0 and replay=False checks nothing; use check=None")

    def key(self, stage: int) -> jax.Array:
        """The perturbed episodes' key for ``stage``."""
        return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(self.seed), _KEY_SALT), stage)


def replay_options(
    options: fitness_lib.FitnessOptions, iterations: int | None = None
) -> fitness_lib.FitnessOptions:
    """The options of a C MuJoCo replay: the run's, with the Newton cap ``iterations`` if given.

    C MuJoCo's Newton solver stops at its tolerance, so a cap above what a step needs
    changes nothing; on the Laikago's box contacts the scene's 4 are not enough (``docs/RESULTS.md``).
    Unset, the replay runs ``options.iterations`` or else ``options.native_iterations``.
    """
    _check_cap("replay iterations", iterations)
    if iterations is None:
        return options
    return dataclasses.replace(options, iterations=iterations)


def _check_cap(name: str, iterations: Any) -> None:
    if iterations is not None and (
        not isinstance(iterations, int) or isinstance(iterations, bool) or iterations < 1
    ):
        raise ValueError(f"{name} must be None or an integer >= 1, got {iterations!r}")


def make_check(
    task: Task,
    num_points: int,
    backend: str,
    options: fitness_lib.FitnessOptions,
    config: CheckConfig,
    replay_iterations: int | None = None,
):
    """Build ``check(knots, env, stage) -> dict`` for one set of knots ``(N, action_dim)``.

    Args:
      task: the run's task.
      num_points: N.
      backend: the run's backend (``"mjx"`` or ``"native"``), for the perturbed episodes.
      options: the run's utility options; their own episodes and noise are
        replaced by the check's.
      config: a :class:`CheckConfig`.
      replay_iterations: the C replay's Newton iteration cap (:func:`replay_options`);
        default the run's solver settings. The perturbed episodes keep the run's.

    Returns:
      A function whose dict (see ``docs/outputs.md``, ``check``) holds
      ``replay`` (or None) and ``perturbed`` (or None). Each part is one jitted
      call, compiled once; the environment is data.
    """
    nominal = dataclasses.replace(
        options,
        episodes=1,
        height_noise=0.0,
        friction_noise=0.0,
        force_noise=0.0,
        mass_noise=0.0,
        robust_gate=False,
    )
    replay = None
    if config.replay:
        replayed = replay_options(nominal, replay_iterations)
        replay = jax.jit(fitness_lib.make_fitness(task, num_points, "native", options=replayed).metrics)
    perturbed = None
    if config.episodes > 0:
        noisy = dataclasses.replace(
            nominal,
            episodes=config.episodes,
            height_noise=config.height_noise,
            friction_noise=config.friction_noise,
            force_noise=config.force_noise,
            mass_noise=config.mass_noise,
            robust_score="mean",
        )
        perturbed = jax.jit(
            fitness_lib.make_fitness(task, num_points, backend, options=noisy).episode_metrics
        )

    def check(knots: Any, env: EnvParams, stage: int) -> dict[str, Any]:
        t0 = time.perf_counter()
        knots = jnp.asarray(knots, jnp.float32)[None]
        out: dict[str, Any] = {"replay": None, "perturbed": None}
        if replay is not None:
            m = replay(knots, env)
            out["replay"] = {
                "success": bool(m.success[0]),
                "utility": float(m.utility[0]),
                "goal_distance": float(m.goal_distance[0]),
                "end_speed": float(m.end_speed[0]),
                "body_contact_time_s": float(m.body_contact_time[0]),
                "diverged": bool(m.diverged[0]),
                "touching_box_at_end": None
                if bool(m.diverged[0])
                else touching_box(task, env, np.asarray(m.final_qpos[0], np.float64)),
            }
        if perturbed is not None:
            em = perturbed(knots, env, config.key(stage))
            utility = np.asarray(em.utility[:, 0], np.float64)
            out["perturbed"] = {
                "episodes": config.episodes,
                "success_rate": float(em.success_rate[0]),
                "mean_utility": float(np.mean(utility)),
                "min_utility": float(np.min(utility)),
                "diverged": int(np.sum(np.asarray(em.diverged[:, 0]))),
                "height_noise": config.height_noise,
                "friction_noise": config.friction_noise,
                "force_noise": config.force_noise,
                "mass_noise": config.mass_noise,
                "seed": config.seed,
            }
        out["time_s"] = time.perf_counter() - t0
        return out

    return check


def touching_box(task: Task, env: EnvParams | float, qpos: Any) -> list[str]:
    """Names of the geoms in contact with the box in state ``qpos`` ``(nq,)``, sorted.

    Host-side, in C MuJoCo: the model on ``env``'s box (m, or an ``EnvParams``)
    set to ``qpos`` and its contacts found (``mj_forward``); a geom counts when
    it penetrates the box or just meets it (contact distance <= 0). An empty
    list: nothing touches the box.
    """
    q = np.asarray(qpos, np.float64)
    if q.shape != (task.mj_model.nq,) or not np.all(np.isfinite(q)):
        raise ValueError(f"qpos must be finite with shape ({task.mj_model.nq},), got {q.shape}")
    env = EnvParams.of(env)
    task.check_env(env)
    model = copy.copy(task.mj_model)
    tasks_lib.apply_env_host(model, env, task)
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    box = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, C.OBSTACLE_GEOM)
    names = set()
    for c in data.contact[: data.ncon]:
        if box in (c.geom1, c.geom2) and c.dist <= 0:
            other = c.geom2 if c.geom1 == box else c.geom1
            names.add(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, other))
    return sorted(names)


def replay_controls(
    task: Task, controls: Any, env: EnvParams | float = 0.0, iterations: int | None = NATIVE_ITERATIONS
) -> np.ndarray:
    """Step ``controls`` through C MuJoCo (float64) from the task's home keyframe.

    Args:
      task: the task the controls were made for.
      controls: ``(steps, nu)`` actuator controls, one row per control step
        (each held for ``task.n_substeps`` physics steps), such as one member's
        ``Fitness.metrics(..., trajectory=True).controls``.
      env: the environment (a box height in m, or an ``EnvParams``).
      iterations: C MuJoCo's Newton iteration cap; default
        ``NATIVE_ITERATIONS``, the native backend's; None: the task's own
        (``tasks.with_solver``, else the scene's).

    Returns:
      qpos ``(steps + 1, nq)`` float64, the initial state first: the states a
      viewer shows. On the native backend, at its solver cap, they equal the
      evaluation's own ``Metrics.trajectory`` (float32) bit for bit; an MJX evaluation's controls
      replayed here are a different simulation (float64 C against float32 MJX)
      and a chaotic jump may end elsewhere.
    """
    ctrl = np.asarray(controls)
    nu = task.mj_model.nu
    if ctrl.ndim != 2 or ctrl.shape[1] != nu:
        raise ValueError(f"controls must have shape (steps, {nu}), got {ctrl.shape}")
    if not np.issubdtype(ctrl.dtype, np.floating) or not np.all(np.isfinite(ctrl)):
        raise ValueError("controls must be finite floating-point numbers")
    env = EnvParams.of(env)
    task.check_env(env)
    # The fitness passes the environment as float32: a box 6e-9 m taller is already another jump.
    env = EnvParams(*(float(np.float32(getattr(env, f.name))) for f in dataclasses.fields(env)))
    _check_cap("iterations", iterations)
    return _native.mj_step_qpos(task, ctrl, iterations=iterations, env=env)


def height_sweep(
    fitness: fitness_lib.Fitness, knots: Any, height: float, offsets: Any, env: EnvParams | None = None
) -> dict[str, Any]:
    """One jump's nominal outcome on boxes around the height it was found on.

    Args:
      fitness: the :class:`~mjx_curriculum.Fitness` that scores it (its backend,
        utility options and the task's success test).
      knots: ``(N, action_dim)`` knots, one member.
      height: the box height the knots were found on, m.
      offsets: ``(H,)`` box height offsets from ``height``, m; those that would
        leave the task's range ``[0, max_box_height]`` are dropped (and each is
        rounded to 1e-9 m).
      env: the other environment fields (friction, force, mass scales); its box
        height is replaced; default nominal.

    Returns:
      A dict of lists, one entry per kept offset, ascending: ``offsets_m``,
      ``heights_m``, ``success``, ``utility``, ``goal_distance_m``,
      ``body_contact_time_s``; and ``band_m``: ``[lo, hi]``, the run of
      consecutive succeeding offsets that contains 0 (``None`` when the knots
      fail at ``height`` itself or 0 is not among the offsets).
    """
    task = fitness.task
    k = _one_member(fitness, knots, height)
    offs = np.asarray(offsets, np.float64)
    if offs.ndim != 1 or offs.size == 0 or not np.all(np.isfinite(offs)):
        raise ValueError(f"offsets must be a non-empty 1-D array of finite numbers, got {offsets!r}")
    offs = np.unique(np.round(offs, 9))  # arange's float noise, not nanometres, is dropped
    heights = height + offs
    keep = (heights >= -1e-12) & (heights <= task.max_box_height + 1e-9)
    if not keep.any():
        raise ValueError(f"no offset keeps the box in [0, {task.max_box_height}] m")
    offs, heights = offs[keep], np.clip(heights[keep], 0.0, task.max_box_height)
    base = EnvParams() if env is None else EnvParams.of(env)
    task.check_env(base)
    envs = EnvParams(
        box_height=jnp.asarray(heights, jnp.float32),
        **{
            f.name: jnp.full(heights.shape, getattr(base, f.name), jnp.float32)
            for f in dataclasses.fields(base)
            if f.name != "box_height"
        },
    )
    m = _sweep_of(fitness)(envs, jnp.asarray(k, jnp.float32))
    success = np.asarray(m.success)[:, 0].astype(bool)
    band = None
    zero = np.flatnonzero(np.isclose(offs, 0.0, atol=1e-12))
    if zero.size and success[zero[0]]:
        lo = hi = int(zero[0])
        while lo > 0 and success[lo - 1]:
            lo -= 1
        while hi < len(success) - 1 and success[hi + 1]:
            hi += 1
        band = [float(offs[lo]), float(offs[hi])]
    return {
        "offsets_m": offs.tolist(),
        "heights_m": heights.tolist(),
        "success": success.tolist(),
        "utility": np.asarray(m.utility, np.float64)[:, 0].tolist(),
        "goal_distance_m": np.asarray(m.goal_distance, np.float64)[:, 0].tolist(),
        "body_contact_time_s": np.asarray(m.body_contact_time, np.float64)[:, 0].tolist(),
        "band_m": band,
    }


def knot_sweep(
    key: jax.Array,
    fitness: fitness_lib.Fitness,
    knots: Any,
    height: float,
    sigmas: Any,
    draws: int = 256,
    env: EnvParams | None = None,
) -> dict[str, Any]:
    """How many perturbations of one jump's knots still succeed on its box.

    For each scale ``sigma`` the knots plus ``sigma`` times ``draws`` standard
    normal draws (the same draws for every scale, from ``key``: the scales
    compare like with like) are rolled out on the box they were found on, all
    scales in one call.

    Args:
      key: PRNG key; the only source of the draws.
      fitness: the :class:`~mjx_curriculum.Fitness` that scores them.
      knots: ``(N, action_dim)`` knots, one member, rad.
      height: the box height, m.
      sigmas: ``(S,)`` perturbation scales, rad (>= 0; 0 repeats the knots).
      draws: D, perturbed members per scale (>= 1).
      env: the other environment fields; its box height is replaced; default nominal.

    Returns:
      A dict of lists, one entry per scale in the given order: ``sigmas``,
      ``successes`` (of D), ``median_utility``, ``best_utility``, and
      ``draws`` (D).
    """
    k = _one_member(fitness, knots, height)
    s = np.asarray(sigmas, np.float64)
    if s.ndim != 1 or s.size == 0 or not np.all(np.isfinite(s) & (s >= 0)):
        raise ValueError(f"sigmas must be a non-empty 1-D array of finite numbers >= 0, got {sigmas!r}")
    if not (isinstance(draws, int) and not isinstance(draws, bool) and draws >= 1):
        raise ValueError(f"draws must be an integer >= 1, got {draws!r}")
    task = fitness.task
    base = EnvParams() if env is None else EnvParams.of(env)
    env = dataclasses.replace(base, box_height=float(min(height, task.max_box_height)))
    task.check_env(env)
    z = np.asarray(jax.random.normal(key, (draws, *k.shape), jnp.float32))
    batch = (k[None, None] + s[:, None, None, None] * z[None]).reshape(-1, *k.shape)
    m = _metrics_of(fitness)(jnp.asarray(batch, jnp.float32), env)
    success = np.asarray(m.success).reshape(s.size, draws)
    utility = np.asarray(m.utility, np.float64).reshape(s.size, draws)
    return {
        "sigmas": s.tolist(),
        "draws": draws,
        "successes": success.sum(axis=1).astype(int).tolist(),
        "median_utility": np.median(utility, axis=1).tolist(),
        "best_utility": utility.max(axis=1).tolist(),
    }


def _one_member(fitness: fitness_lib.Fitness, knots: Any, height: float) -> np.ndarray:
    """``knots`` as one member's finite ``(N, action_dim)`` array; ``ValueError`` on them or ``height``."""
    k = np.asarray(knots)
    if k.shape != fitness.knot_shape:
        raise ValueError(f"knots must have shape {fitness.knot_shape}, got {k.shape}")
    if not np.issubdtype(k.dtype, np.floating) or not np.all(np.isfinite(k)):
        raise ValueError("knots must be finite floating-point numbers")
    top = fitness.task.max_box_height
    if not (np.isfinite(height) and 0.0 <= height <= top + 1e-9):
        raise ValueError(f"height must be in [0, {top}] m, got {height}")
    return k


@functools.lru_cache(maxsize=8)
def _sweep_of(fitness: fitness_lib.Fitness):
    # One compiled sweep per fitness (by identity; the heights are data): another sweep of as many
    # heights does not compile again.
    return jax.jit(jax.vmap(lambda env, knots: fitness.metrics(knots[None], env), in_axes=(0, None)))


@functools.lru_cache(maxsize=8)
def _metrics_of(fitness: fitness_lib.Fitness):
    # One compiled evaluation per fitness: another jump, box or scale of as many members reuses it.
    return jax.jit(fitness.metrics)
