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

:func:`replay_controls` is the replay for a viewer: the controls one
evaluation applied (``Fitness.metrics(..., trajectory=True).controls``) stepped
again through a plain float64 ``mj_step`` loop. For a native-backend
evaluation it repeats that evaluation's states exactly.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_curriculum import _native, robust
from mjx_curriculum import fitness as fitness_lib
from mjx_curriculum.tasks import EnvParams, Task

__all__ = ["CheckConfig", "make_check", "replay_controls"]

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


def make_check(
    task: Task,
    num_points: int,
    backend: str,
    options: fitness_lib.FitnessOptions,
    config: CheckConfig,
):
    """Build ``check(knots, env, stage) -> dict`` for one set of knots ``(N, action_dim)``.

    Args:
      task: the run's task.
      num_points: N.
      backend: the run's backend (``"mjx"`` or ``"native"``), for the perturbed episodes.
      options: the run's utility options; their own episodes and noise are
        replaced by the check's.
      config: a :class:`CheckConfig`.

    Returns:
      A function whose dict (see ``docs/outputs.md``, ``check``) holds
      ``replay`` (or None) and ``perturbed`` (or None). Each part is one jitted
      call, compiled once; the environment is data.
    """
    nominal = dataclasses.replace(
        options, episodes=1, height_noise=0.0, friction_noise=0.0, force_noise=0.0, mass_noise=0.0
    )
    replay = None
    if config.replay:
        replay = jax.jit(fitness_lib.make_fitness(task, num_points, "native", options=nominal).metrics)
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


def replay_controls(task: Task, controls: Any, env: EnvParams | float = 0.0) -> np.ndarray:
    """Step ``controls`` through C MuJoCo (float64) from the task's home keyframe.

    Args:
      task: the task the controls were made for.
      controls: ``(steps, nu)`` actuator controls, one row per control step
        (each held for ``task.n_substeps`` physics steps), such as one member's
        ``Fitness.metrics(..., trajectory=True).controls``.
      env: the environment (a box height in m, or an ``EnvParams``).

    Returns:
      qpos ``(steps + 1, nq)`` float64, the initial state first: the states a
      viewer shows. On the native backend they equal the evaluation's own
      ``Metrics.trajectory`` (float32) bit for bit; an MJX evaluation's controls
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
    return _native.mj_step_qpos(task, ctrl, env=env)
