"""Curricular policy search (paper, section II) and the direct baseline.

The curriculum is a list of M environments interpolated from the base task
(flat ground) to the target (the tallest box). Stage 0 starts an evosax
strategy at the zero knots (the home pose held) or at ``initial_knots``; every later stage starts it
with its mean at the previous stage's best member and sigma reset to
``config.sigma`` (``keep_covariance`` carries CMA-ES's covariance over). A stage
fails when its best member is not a success; the run then stops unless
``continue_on_failure``. With ``restart_patience`` the strategy restarts inside
a stage whenever its best has not improved for that many generations: mean at
the stage's best member, step size back to ``restart_sigma`` (default
``sigma``), covariance the identity, a fresh key. The baseline uses the same
rule, and neither run gets more generations for it. With ``retime`` each
stage's start is the best of its warm start and the warm start's retimings
(``mjx_curriculum.retime``: the same knots run up to ``retime`` knot intervals
earlier or later), evaluated in one batch. With ``refine`` each
stage's best is then refined by gradient ascent through MJX
(``mjx_curriculum.refine``); the refined knots replace it only if they score
higher and keep a success a success.

Compilation: one jitted program advances the search by ``chunk`` generations
(a ``lax.scan`` whose body asks, evaluates the whole population in one fitness
call, and tells). The stage's environment and the number of active
generations are traced arguments, so the driver runs that single compiled
program stage after stage: one compilation per curriculum, tested. The driver
checkpoints between chunks.

evosax minimises, so it is told ``-utility``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import evosax.algorithms as ea
import jax
import jax.numpy as jnp
import numpy as np

from mjx_curriculum import check as check_lib
from mjx_curriculum import checkpoint as ckpt_lib
from mjx_curriculum import fitness as fitness_lib
from mjx_curriculum import refine as refine_lib
from mjx_curriculum import retime as retime_lib
from mjx_curriculum import robust as robust_lib
from mjx_curriculum import sharding
from mjx_curriculum import tasks as tasks_lib
from mjx_curriculum.tasks import EnvParams, Task

__all__ = [
    "STRATEGIES",
    "CurriculumConfig",
    "CurriculumResult",
    "EnvAxis",
    "Progress",
    "StageResult",
    "default_population",
    "run_baseline",
    "run_curriculum",
]

STRATEGIES: dict[str, type] = {
    "CMA_ES": ea.CMA_ES,
    "Sep_CMA_ES": ea.Sep_CMA_ES,
    "SNES": ea.SNES,
}

ENV_FIELDS = tuple(f.name for f in dataclasses.fields(EnvParams))


def default_population(num_dims: int) -> int:
    """CMA-ES's default population ``4 + floor(3 ln n)`` (18 for 120 parameters)."""
    return 4 + math.floor(3 * math.log(num_dims))


@dataclasses.dataclass(frozen=True)
class EnvAxis:
    """One environment field interpolated linearly from ``base`` to ``target``.

    ``field`` is an :class:`~mjx_curriculum.tasks.EnvParams` field:
    ``box_height`` (m), ``friction_scale`` or ``force_scale``.
    """

    field: str
    base: float
    target: float

    def __post_init__(self):
        if self.field not in ENV_FIELDS:
            raise ValueError(f"unknown environment field {self.field!r}; valid: {', '.join(ENV_FIELDS)}")
        for name in ("base", "target"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"EnvAxis.{name} must be finite, got {getattr(self, name)}")

    def values(self, stages: int) -> np.ndarray:
        return np.linspace(self.base, self.target, stages)


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    """Everything that defines a run (and its checkpoint fingerprint).

    Attributes:
      stages: M; default ``len(heights)`` or the task's curriculum length.
      heights: box height per stage, m, non-decreasing; default the task's
        curriculum (or ``linspace(0, task target, stages)`` when only
        ``stages`` is given).
      axes: further interpolated fields (friction, force limits), each an
        :class:`EnvAxis`; box height is interpolated through ``heights``.
      generations: K, generations per stage (the baseline gets M x K).
      population: members per generation; default CMA-ES's for the dimension.
      sigma: initial step size at every stage start, knot units (rad for the Laikago).
      sigma_max: upper bound on the step size during the search (the strategy's
        ``std_max``); default none (evosax's 1e8).
      sigma_min: lower bound on the step size (``std_min``; CMA_ES and
        Sep_CMA_ES). A long stagnating run otherwise lets it underflow (seen:
        1e-38 after 8000 generations, then NaN and every member diverged).
      strategy: ``"CMA_ES"`` (default), ``"Sep_CMA_ES"`` or ``"SNES"``.
      seed: PRNG seed.
      num_points: N, knots per action dimension.
      backend: fitness backend, ``"auto"``, ``"mjx"`` or ``"native"``.
      continue_on_failure: go on after a stage whose best member fails.
      keep_covariance: start each stage with the previous stage's covariance
        (CMA-ES family only) instead of the identity.
      checkpoint_every: generations between checkpoints (and the length of the
        compiled chunk); default K (one chunk per stage).
      stop_when_solved: end a stage at the first chunk boundary (every
        ``checkpoint_every`` generations) where its best member is a success,
        instead of running all K generations; the baseline likewise stops once
        solved. Measures time to solve; the stage's ``generations`` is what ran.
      restart_patience: restart the strategy (see the module docstring) after
        this many generations without a better best member; default none
        (never). The stage's generation budget is unchanged.
      restart_sigma: step size of a restart, knot units; default ``sigma``.
      retime: at each stage start, also evaluate the warm start run 1 to
        ``retime`` knot intervals (``T / N`` each) earlier or later
        (``mjx_curriculum.retime``), in one batch, and start the strategy at
        the best of them; 0 (default) is off. Costs one batch of
        ``2 (N - 1) retime - retime (retime + 1)`` extra rollouts (times the
        episodes) a stage: 160 for N = 20 and retime 5; counted in ``env_steps``.
      refine: a :class:`~mjx_curriculum.refine.RefineConfig` to refine each
        stage's best by gradient ascent after CMA-ES; default none (off).
      check: a :class:`~mjx_curriculum.check.CheckConfig`: each stage's best
        (and the baseline's) is replayed in C MuJoCo and rolled out in
        perturbed episodes, and the outcome reported; default none (off). It
        measures only: the search and the checkpoint fingerprint ignore it.
      fitness_options: a :class:`~mjx_curriculum.fitness.FitnessOptions`.
    """

    stages: int | None = None
    heights: tuple[float, ...] | None = None
    axes: tuple[EnvAxis, ...] = ()
    generations: int = 100
    population: int | None = None
    sigma: float = 0.3
    sigma_max: float | None = None
    sigma_min: float = 1e-6
    strategy: str = "CMA_ES"
    seed: int = 0
    num_points: int = 20
    backend: str = "auto"
    continue_on_failure: bool = False
    keep_covariance: bool = False
    checkpoint_every: int | None = None
    stop_when_solved: bool = False
    restart_patience: int | None = None
    restart_sigma: float | None = None
    retime: int = 0
    refine: refine_lib.RefineConfig | None = None
    check: check_lib.CheckConfig | None = None
    fitness_options: fitness_lib.FitnessOptions = dataclasses.field(
        default_factory=fitness_lib.FitnessOptions
    )

    def __post_init__(self):
        if self.heights is not None:
            object.__setattr__(self, "heights", tuple(float(h) for h in self.heights))
            hs = np.asarray(self.heights)
            if hs.size == 0:
                raise ValueError("heights must not be empty")
            if not np.all(np.isfinite(hs)) or np.any(hs < 0):
                raise ValueError(f"heights must be finite and >= 0, got {self.heights}")
            if np.any(np.diff(hs) < 0):
                raise ValueError(f"heights must be non-decreasing, got {self.heights}")
            if self.stages is not None and self.stages != hs.size:
                raise ValueError(f"stages={self.stages} but {hs.size} heights were given")
        if self.stages is not None and (not isinstance(self.stages, int) or self.stages < 1):
            raise ValueError(f"stages must be an integer >= 1, got {self.stages!r}")
        object.__setattr__(self, "axes", tuple(self.axes))
        fields = [a.field for a in self.axes]
        if "box_height" in fields:
            raise ValueError("interpolate box height through `heights`, not an EnvAxis")
        if len(set(fields)) != len(fields):
            raise ValueError(f"each field may be interpolated once, got {fields}")
        if not isinstance(self.generations, int) or self.generations < 1:
            raise ValueError(f"generations must be an integer >= 1, got {self.generations!r}")
        if self.population is not None and (not isinstance(self.population, int) or self.population < 2):
            raise ValueError(f"population must be an integer >= 2, got {self.population!r}")
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"sigma must be > 0, got {self.sigma}")
        if self.sigma_max is not None and not (
            math.isfinite(self.sigma_max) and self.sigma_max >= self.sigma
        ):
            raise ValueError(f"sigma_max must be >= sigma ({self.sigma}), got {self.sigma_max}")
        if not (math.isfinite(self.sigma_min) and 0 <= self.sigma_min <= self.sigma):
            raise ValueError(f"sigma_min must be in [0, sigma ({self.sigma})], got {self.sigma_min}")
        if self.sigma_max is not None and self.strategy == "SNES":
            raise ValueError("sigma_max is supported by CMA_ES and Sep_CMA_ES, not SNES")
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {self.strategy!r}; valid: {', '.join(STRATEGIES)}")
        if not isinstance(self.num_points, int) or self.num_points < 2:
            raise ValueError(f"num_points must be an integer >= 2, got {self.num_points!r}")
        if self.backend not in fitness_lib.BACKENDS:
            raise ValueError(f"unknown backend {self.backend!r}; valid: {', '.join(fitness_lib.BACKENDS)}")
        if self.checkpoint_every is not None and (
            not isinstance(self.checkpoint_every, int) or self.checkpoint_every < 1
        ):
            raise ValueError(f"checkpoint_every must be an integer >= 1, got {self.checkpoint_every!r}")
        if self.restart_patience is not None and (
            not isinstance(self.restart_patience, int) or self.restart_patience < 1
        ):
            raise ValueError(f"restart_patience must be an integer >= 1, got {self.restart_patience!r}")
        if not isinstance(self.retime, int) or isinstance(self.retime, bool) or self.retime < 0:
            raise ValueError(f"retime must be an integer >= 0, got {self.retime!r}")
        if self.retime > self.num_points - 2:
            raise ValueError(
                f"retime must be at most num_points - 2 = {self.num_points - 2} (the first and last "
                f"knots are kept), got {self.retime}"
            )
        if self.refine is not None and not robust_lib.is_nominal(self.fitness_options):
            raise ValueError("refine supports the nominal fitness only (episodes=1, no noise)")
        if self.restart_sigma is not None:
            if not (math.isfinite(self.restart_sigma) and self.restart_sigma > 0):
                raise ValueError(f"restart_sigma must be > 0, got {self.restart_sigma}")
            if self.sigma_max is not None and self.restart_sigma > self.sigma_max:
                raise ValueError(
                    f"restart_sigma ({self.restart_sigma}) must not exceed sigma_max ({self.sigma_max})"
                )

    # ---- resolution against a task ------------------------------------------------------------
    def resolved_heights(self, task: Task) -> tuple[float, ...]:
        if self.heights is not None:
            heights = self.heights
        elif self.stages is None or self.stages == len(task.heights):
            heights = task.heights
        else:
            heights = tuple(np.linspace(0.0, task.heights[-1], self.stages).tolist())
        if max(heights) > task.max_box_height + 1e-9:
            raise ValueError(
                f"heights up to {max(heights)} m exceed the task's limit {task.max_box_height} m"
            )
        return tuple(float(h) for h in heights)

    def stage_envs(self, task: Task) -> list[EnvParams]:
        """The M environments, base to target."""
        heights = self.resolved_heights(task)
        values = {"box_height": np.asarray(heights)}
        for axis in self.axes:
            values[axis.field] = axis.values(len(heights))
        envs = []
        for i in range(len(heights)):
            env = EnvParams(**{k: float(v[i]) for k, v in values.items()})
            task.check_env(env)
            envs.append(env)
        return envs

    def resolved_population(self, task: Task) -> int:
        return self.population or default_population(self.num_points * task.action_dim)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["axes"] = [dataclasses.asdict(a) for a in self.axes]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CurriculumConfig:
        """The inverse of :meth:`to_dict` (e.g. a run folder's ``config.json``)."""
        d = dict(d)
        d["axes"] = tuple(EnvAxis(**a) for a in d.get("axes", ()))
        d["fitness_options"] = fitness_lib.FitnessOptions(**d.get("fitness_options", {}))
        if d.get("refine") is not None:
            d["refine"] = refine_lib.RefineConfig(**d["refine"])
        if d.get("check") is not None:
            d["check"] = check_lib.CheckConfig(**d["check"])
        if d.get("heights") is not None:
            d["heights"] = tuple(d["heights"])
        return cls(**d)


class Progress(NamedTuple):
    """One generation's report to the host, for progress bars."""

    run: str  # "curriculum" or "baseline"
    stage: int
    generation: int
    generations: int
    best_utility: float
    mean_utility: float
    best_so_far: float
    solved_stages: int = 0  # stages of this run solved so far


@dataclasses.dataclass
class StageResult:
    """One stage's outcome."""

    index: int
    env: dict[str, float]
    generations: int
    best_utility: float
    success: bool
    best_knots: np.ndarray
    initial_knots: np.ndarray
    best_per_generation: np.ndarray
    mean_per_generation: np.ndarray
    sigma_per_generation: np.ndarray  # the strategy's step size after each generation (mean over dims)
    initial_utility: float
    final_position: list[float]
    goal_distance: float
    uprightness: float
    max_height: float
    diverged: bool
    wall_time: float
    # Over R perturbed episodes (FitnessOptions.episodes / noise); None for the nominal fitness.
    robust_utility: float | None = None
    success_rate: float | None = None
    min_uprightness: float | None = None  # lowest cos(tilt) of the torso over the episode
    end_speed: float | None = None  # largest torso speed over the end window (Task.settle_time), m/s
    body_contact_time: float | None = None  # s that the torso body's geoms touched the box
    restarts: int = 0  # strategy restarts within the stage (CurriculumConfig.restart_patience)
    refinement: dict[str, Any] | None = None  # what gradient refinement did (CurriculumConfig.refine)
    check: dict[str, Any] | None = None  # replay and perturbed episodes (CurriculumConfig.check)
    retime: dict[str, Any] | None = None  # how the stage's start was retimed (CurriculumConfig.retime)

    def summary(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "env": self.env,
            "generations": self.generations,
            "best_utility": self.best_utility,
            "initial_utility": self.initial_utility,
            "success": self.success,
            "final_position": self.final_position,
            "goal_distance": self.goal_distance,
            "uprightness": self.uprightness,
            "max_height": self.max_height,
            "diverged": self.diverged,
            "wall_time_s": self.wall_time,
            "robust_utility": self.robust_utility,
            "success_rate": self.success_rate,
            "min_uprightness": self.min_uprightness,
            "end_speed": self.end_speed,
            "body_contact_time_s": self.body_contact_time,
            "restarts": self.restarts,
            "refinement": self.refinement,
            "check": self.check,
            "retime": self.retime,
        }


@dataclasses.dataclass
class CurriculumResult:
    """A whole run: the stages done, where it stopped, and its timing."""

    run: str
    task: str
    backend: str
    population: int
    config: dict[str, Any]
    stages: list[StageResult]
    planned_stages: int
    failed_stage: int | None  # first stage whose best member failed
    wall_time: float
    compile_time: float
    env_steps: int

    @property
    def solved(self) -> bool:
        """Every planned stage ran and the last one succeeded."""
        return len(self.stages) == self.planned_stages and self.stages[-1].success

    @property
    def best_knots(self) -> np.ndarray:
        return self.stages[-1].best_knots

    def last_solved(self) -> StageResult | None:
        solved = [s for s in self.stages if s.success]
        return solved[-1] if solved else None

    def summary(self) -> dict[str, Any]:
        return {
            "run": self.run,
            "task": self.task,
            "backend": self.backend,
            "population": self.population,
            "planned_stages": self.planned_stages,
            "completed_stages": len(self.stages),
            "failed_stage": self.failed_stage,
            "solved": self.solved,
            "wall_time_s": self.wall_time,
            "compile_time_s": self.compile_time,
            "env_steps": self.env_steps,
            "stages": [s.summary() for s in self.stages],
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """Arrays for ``np.savez``: per stage best knots and learning curves."""
        out = {}
        for s in self.stages:
            out[f"stage{s.index}_best_knots"] = s.best_knots
            out[f"stage{s.index}_initial_knots"] = s.initial_knots
            out[f"stage{s.index}_best_per_generation"] = s.best_per_generation
            out[f"stage{s.index}_mean_per_generation"] = s.mean_per_generation
            out[f"stage{s.index}_sigma_per_generation"] = s.sigma_per_generation
        return out


# ---- the compiled search ------------------------------------------------------------------------
class _Search:
    """The jitted pieces of one run: stage start, a chunk of generations, best-member metrics."""

    def __init__(
        self, task: Task, config: CurriculumConfig, fitness: fitness_lib.Fitness, run: str, total: int
    ):
        self.task = task
        self.config = config
        self.fitness = fitness
        self.run = run
        self.total = total
        self.population = config.resolved_population(task)
        self.knot_shape = fitness.knot_shape
        template = jnp.zeros(self.knot_shape[0] * self.knot_shape[1], jnp.float32)
        self.strategy = STRATEGIES[config.strategy](population_size=self.population, solution=template)
        self.params = self.strategy.default_params.replace(std_init=jnp.asarray(config.sigma, jnp.float32))
        if config.sigma_max is not None:
            self.params = self.params.replace(std_max=config.sigma_max)
        if hasattr(self.params, "std_min"):
            self.params = self.params.replace(std_min=config.sigma_min)
        sigma = config.restart_sigma if config.restart_sigma is not None else config.sigma
        self.restart_params = self.params.replace(std_init=jnp.asarray(sigma, jnp.float32))
        self.start = jax.jit(self._start)
        self.advance = jax.jit(self._advance, static_argnames=("chunk",))
        self.evaluate = jax.jit(fitness.metrics)
        self.robust = not robust_lib.is_nominal(fitness.options)
        self.evaluate_episodes = jax.jit(fitness.episode_metrics)
        self.refiner = None
        # Scored by this run's own fitness, so the guard compares like with like.
        if config.refine is not None:
            self.refiner = jax.jit(
                refine_lib.make_refiner(
                    task, config.num_points, config.refine, config.fitness_options, scoring=fitness
                )
            )

    def _start(self, key: jax.Array, mean: jax.Array, covariance: tuple, has_previous: jax.Array) -> Any:
        """A fresh strategy state at ``mean``; with ``keep_covariance``, ``covariance`` = (C, B, D) carries over."""
        state = self.strategy.init(key, mean, self.params)
        if self.config.keep_covariance and hasattr(state, "C"):
            keep = lambda new, old: jnp.where(has_previous, old.astype(new.dtype), new)  # noqa: E731
            c, b, d = covariance
            state = state.replace(C=keep(state.C, c), B=keep(state.B, b), D=keep(state.D, d))
        return state

    def covariance_of(self, state: Any | None) -> tuple:
        """(C, B, D) of a CMA-family state as float32 (identity when ``state`` is None or has none)."""
        dim = self.knot_shape[0] * self.knot_shape[1]
        if state is None or not hasattr(state, "C"):
            return (
                jnp.eye(dim, dtype=jnp.float32),
                jnp.eye(dim, dtype=jnp.float32),
                jnp.ones(dim, jnp.float32),
            )
        return tuple(jnp.asarray(x, jnp.float32) for x in (state.C, state.B, state.D))

    def _advance(
        self,
        carry: dict,
        env: EnvParams,
        stage: jax.Array,
        start: jax.Array,
        active: jax.Array,
        episodes_key: jax.Array,
        chunk: int,
    ):
        """Run ``chunk`` generations; those with index >= ``active`` leave the carry unchanged."""
        pop, (n, a) = self.population, self.knot_shape
        report = functools.partial(_report, self.run, self.total)

        mesh = self.fitness._active_mesh()

        def generation(carry, i):
            key, k_ask, k_tell = jax.random.split(carry["key"], 3)
            x, state = self.strategy.ask(k_ask, carry["es"], self.params)
            x = sharding.replicate(x, mesh)
            # The stage's one draw of perturbed episodes (ignored by the nominal fitness).
            utility = sharding.replicate(self.fitness(x.reshape(pop, n, a), env, episodes_key), mesh)
            new_state, _ = self.strategy.tell(k_tell, x, -utility, state, self.params)
            best = jnp.argmax(utility)
            improved = utility[best] > carry["best_utility"]
            best_x = jnp.where(improved, x[best], carry["best_x"])
            stall = jnp.where(improved, 0, carry["stall"] + 1)
            restarts = carry["restarts"]
            if self.config.restart_patience is not None:
                # A stagnating search starts again around the best it found (it may have drifted away).
                restart = stall >= self.config.restart_patience
                # A key of its own, derived so that runs without restarts keep their random stream.
                fresh = self.strategy.init(jax.random.fold_in(k_tell, 1), best_x, self.restart_params)
                new_state = jax.tree.map(
                    lambda f, s: jnp.where(restart, f, s).astype(s.dtype), fresh, new_state
                )
                stall = jnp.where(restart, 0, stall)
                restarts = restarts + restart.astype(jnp.int32)
            new = {
                "key": key,
                "es": new_state,
                "best_x": best_x,
                "best_utility": jnp.where(improved, utility[best], carry["best_utility"]),
                "stall": stall,
                "restarts": restarts,
            }
            is_active = i < active
            carry = jax.tree.map(lambda u, v: jnp.where(is_active, u, v), new, carry)
            stats = (utility[best], jnp.mean(utility), jnp.mean(carry["es"].std))
            jax.debug.callback(report, stage, start + i, stats[0], stats[1], carry["best_utility"], is_active)
            return carry, stats

        return jax.lax.scan(generation, carry, jnp.arange(chunk))


_PROGRESS: list[Callable[[Progress], None] | None] = [None]
_SOLVED = [0]  # host-side count of solved stages, for the progress reports
# Ctrl-C that lands inside the progress callback: raised inside XLA it would surface as a runtime
# error with the chunk half done; instead it is noted and re-raised once the chunk is saved.
_INTERRUPTED = [False]


def _report(run, total, stage, generation, best, mean, best_so_far, active) -> None:
    callback = _PROGRESS[0]
    if callback is None or not bool(active):
        return
    progress = Progress(
        run=run,
        stage=int(stage),
        generation=int(generation) + 1,
        generations=int(total),
        best_utility=float(best),
        mean_utility=float(mean),
        best_so_far=float(best_so_far),
        solved_stages=_SOLVED[0],
    )
    try:
        callback(progress)
    except KeyboardInterrupt:
        _INTERRUPTED[0] = True


class _CompileTimer:
    """Sums XLA backend compile time while active."""

    EVENT = "/jax/core/compile/backend_compile_duration"

    def __init__(self):
        self.seconds = 0.0

    def _listener(self, event: str, duration: float, **_: Any) -> None:
        if event == self.EVENT:
            self.seconds += duration

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self._listener)
        return self

    def __exit__(self, *exc):
        try:
            jax.monitoring.unregister_event_duration_listener(self._listener)
        except Exception:
            pass


def _run(
    task: Task,
    config: CurriculumConfig,
    run: str,
    envs: list[EnvParams],
    generations: int,
    stop_on_failure: bool,
    checkpoint_dir: str | Path | None,
    progress: Callable[[Progress], None] | None,
    mesh: Any = None,
    initial_knots: Any = None,
) -> CurriculumResult:
    t0 = time.perf_counter()
    fitness = fitness_lib.make_fitness(
        task, config.num_points, config.backend, options=config.fitness_options, mesh=mesh
    )
    search = _Search(task, config, fitness, run, generations)
    chunk = min(config.checkpoint_every or generations, generations)
    config_dict = dict(config.to_dict(), run=run, task=task.name)
    if math.isfinite(task.max_body_contact):  # part of the success test, which ends stages early
        config_dict["max_body_contact"] = task.max_body_contact
    start_knots = _initial_knots(initial_knots, search.knot_shape)
    if initial_knots is not None:  # part of the fingerprint: a resume must start from the same knots
        config_dict["initial_knots"] = start_knots.tolist()
    checkpointer = None
    if checkpoint_dir is not None:
        # The check only measures: a resumed run may add or change it. Options added since, when
        # off, leave the fingerprint as it was before they existed: older run folders still resume.
        searched = {k: v for k, v in config_dict.items() if k != "check" and not (k == "retime" and v == 0)}
        searched["fitness_options"] = {
            k: v
            for k, v in searched["fitness_options"].items()
            if not (k in ("speed_penalty", "contact_penalty") and v == 0)
        }
        checkpointer = ckpt_lib.Checkpointer(Path(checkpoint_dir), ckpt_lib.fingerprint(searched))
    checker = None
    if config.check is not None:
        checker = _check_for(task, config.num_points, fitness.backend, config.fitness_options, config.check)

    root = jax.random.PRNGKey(config.seed)

    def fresh_carry(stage: int, mean: jax.Array, previous: Any, mean_utility: float) -> dict:
        # The warm start itself is the stage's first candidate, so a stage never ends worse than it began.
        key = jax.random.fold_in(root, stage)
        key, k_init = jax.random.split(key)
        return {
            "key": key,
            "es": search.start(
                k_init, mean, search.covariance_of(previous), jnp.asarray(previous is not None)
            ),
            "best_x": jnp.asarray(mean, jnp.float32),
            "best_utility": jnp.asarray(mean_utility, jnp.float32),
            "stall": jnp.int32(0),  # generations since the best last improved
            "restarts": jnp.int32(0),
        }

    def utility_of(flat: jax.Array, env: EnvParams) -> float:
        return float(search.evaluate(jnp.reshape(flat, (1, *search.knot_shape)), env).utility[0])

    def episodes_key(stage: int) -> jax.Array:
        # One draw of perturbed episodes per stage: the search's objective stays fixed within the
        # stage, so "best so far" compares like with like. The stage's report uses another draw.
        return jax.random.fold_in(jax.random.PRNGKey(config.seed), 2_000_000 + stage)

    def objective_batch(knots: Any, env: EnvParams, stage: int) -> np.ndarray:
        """What the search maximises, for each of ``knots`` ``(C, N, action_dim)`` in one call: the
        nominal utility, or the robust score of the stage's episodes."""
        batch = jnp.asarray(knots, jnp.float32)
        if not search.robust:
            return np.asarray(search.evaluate(batch, env).utility)
        return np.asarray(search.evaluate_episodes(batch, env, episodes_key(stage)).score)

    def objective_of(flat: jax.Array, env: EnvParams, stage: int) -> float:
        return float(objective_batch(jnp.reshape(flat, (1, *search.knot_shape)), env, stage)[0])

    def retimed(knots: np.ndarray, env: EnvParams, stage: int) -> tuple[np.ndarray, dict | None]:
        """The stage's start: ``knots`` or its best retiming (``config.retime``), and what was done."""
        if config.retime == 0:
            return knots, None
        t0 = time.perf_counter()
        shifted, shifts = retime_lib.candidates(knots, config.retime)
        if all(np.array_equal(c, knots) for c in shifted):  # e.g. the home pose held: nothing to move
            return knots, None
        # The original first: on a tie it is kept.
        scores = objective_batch(np.concatenate([knots[None], shifted]), env, stage)
        progress_state["retime_rollouts"] += len(shifted) + 1
        scores = np.where(np.isnan(scores), -np.inf, scores)
        best = int(np.argmax(scores))
        info = {
            "candidates": len(shifted),
            "utility_before": float(scores[0]),
            "utility_after": float(scores[best]),
            "shift": None if best == 0 else shifts[best - 1].to_dict(),
            "time_s": time.perf_counter() - t0,  # part of the stage's wall_time_s
        }
        return (knots if best == 0 else shifted[best - 1]), info

    progress_state: dict[str, Any] = {
        "stage": 0,
        "generation": 0,
        "stages": [],
        "best": [],
        "sigma": [],
        "mean": [],
        "done": False,
        "wall_time": 0.0,
        "compile_time": 0.0,
        "initial_utility": None,
        "retime": None,
        "retime_rollouts": 0,
    }
    start = jnp.asarray(start_knots.reshape(-1))
    carry = fresh_carry(0, start, None, -np.inf)
    restored = checkpointer.restore(carry) if checkpointer is not None else None
    if restored is not None:
        carry, progress_state = restored
        progress_state.setdefault("retime", None)
        progress_state.setdefault("retime_rollouts", 0)
    else:
        with _CompileTimer() as start_timer:  # the start's evaluations compile too (on MJX)
            start_knots, progress_state["retime"] = retimed(start_knots, envs[0], 0)
            start = jnp.asarray(start_knots.reshape(-1))
            progress_state["initial_utility"] = utility_of(start, envs[0])
            progress_state["initial_knots"] = start_knots.reshape(-1).tolist()
            carry = fresh_carry(0, start, None, objective_of(start, envs[0], 0))
        progress_state["compile_time"] += start_timer.seconds
    stage_results = [_stage_from_json(s) for s in progress_state["stages"]]

    _PROGRESS[0] = progress
    _INTERRUPTED[0] = False
    _SOLVED[0] = sum(s.success for s in stage_results)
    env_steps_per_gen = search.population * fitness.options.episodes * task.num_steps * task.n_substeps
    with _CompileTimer() as timer:
        try:
            while not progress_state["done"]:
                stage = progress_state["stage"]
                env = envs[stage]
                stage_t0 = time.perf_counter()
                m = None  # the evaluation of the best knots that decides the stage, once made
                while progress_state["generation"] < generations:
                    gen = progress_state["generation"]
                    active = min(chunk, generations - gen)
                    carry, (best, mean, sigma) = search.advance(
                        carry,
                        env,
                        jnp.int32(stage),
                        jnp.int32(gen),
                        jnp.int32(active),
                        episodes_key(stage),
                        chunk=chunk,
                    )
                    progress_state["best"] += np.asarray(best)[:active].tolist()
                    progress_state["mean"] += np.asarray(mean)[:active].tolist()
                    progress_state["sigma"] += np.asarray(sigma)[:active].tolist()
                    progress_state["generation"] = gen + active
                    if config.stop_when_solved and progress_state["generation"] < generations:
                        m = search.evaluate(jnp.reshape(carry["best_x"], (1, *search.knot_shape)), env)
                        if bool(m.success[0]):
                            break
                    if checkpointer is not None and progress_state["generation"] < generations:
                        _save(checkpointer, carry, progress_state, timer, t0)
                    if _INTERRUPTED[0] and progress_state["generation"] < generations:
                        raise KeyboardInterrupt  # after the save: the chunk's work is kept
                best_knots = np.asarray(carry["best_x"]).reshape(search.knot_shape)
                if m is None or not bool(m.success[0]):
                    # One evaluation per stage result: repeated rollouts of a chaotic jump on a GPU
                    # can differ (docs/RESULTS.md), so a second look could contradict the first.
                    m = search.evaluate(jnp.asarray(best_knots)[None], env)
                refinement = None
                if search.refiner is not None:
                    best_knots, m, refinement = _refine_stage(search, best_knots, m, env)
                result = StageResult(
                    index=stage,
                    env={k: float(getattr(env, k)) for k in ENV_FIELDS},
                    generations=progress_state["generation"],
                    best_utility=float(m.utility[0]),
                    success=bool(m.success[0]),
                    best_knots=best_knots,
                    initial_knots=np.asarray(progress_state["initial_knots"], np.float32).reshape(
                        search.knot_shape
                    ),
                    best_per_generation=np.asarray(progress_state["best"], np.float32),
                    mean_per_generation=np.asarray(progress_state["mean"], np.float32),
                    sigma_per_generation=np.asarray(progress_state["sigma"], np.float32),
                    initial_utility=float(progress_state["initial_utility"]),
                    final_position=np.asarray(m.final_position[0]).tolist(),
                    goal_distance=float(m.goal_distance[0]),
                    uprightness=float(m.uprightness[0]),
                    max_height=float(m.max_height[0]),
                    diverged=bool(m.diverged[0]),
                    min_uprightness=float(m.min_uprightness[0]),
                    end_speed=float(m.end_speed[0]),
                    body_contact_time=float(m.body_contact_time[0]),
                    restarts=int(carry["restarts"]),
                    refinement=refinement,
                    wall_time=time.perf_counter()
                    - stage_t0
                    + (progress_state["retime"] or {}).get("time_s", 0.0),
                    # After the stage's clock: the check is not part of its time to solve.
                    check=None if checker is None else checker(best_knots, env, stage),
                    retime=progress_state["retime"],
                    **_episode_summary(search, best_knots, env, config.seed, stage),
                )
                stage_results.append(result)
                _SOLVED[0] += int(result.success)
                progress_state["stages"].append(_stage_to_json(result))
                if stage == len(envs) - 1 or (stop_on_failure and not result.success):
                    progress_state["done"] = True
                else:
                    next_stage = stage + 1
                    warm_knots, progress_state["retime"] = retimed(best_knots, envs[next_stage], next_stage)
                    warm = jnp.asarray(warm_knots.reshape(-1))
                    # Utility of the warm start in the new environment: the paper's "drop".
                    progress_state["initial_utility"] = utility_of(warm, envs[next_stage])
                    progress_state["initial_knots"] = warm_knots.reshape(-1).tolist()
                    carry = fresh_carry(
                        next_stage, warm, carry["es"], objective_of(warm, envs[next_stage], next_stage)
                    )
                    progress_state.update(stage=next_stage, generation=0, best=[], mean=[], sigma=[])
                if checkpointer is not None:
                    _save(checkpointer, carry, progress_state, timer, t0)
                if _INTERRUPTED[0] and not progress_state["done"]:
                    raise KeyboardInterrupt
        except jax.errors.JaxRuntimeError as e:
            # Ctrl-C inside a host callback (the native rollout, say) reaches here wrapped by XLA.
            if "KeyboardInterrupt" in str(e):
                raise KeyboardInterrupt from e
            raise
        finally:
            _PROGRESS[0] = None
            if checkpointer is not None:
                checkpointer.close()
    failed = next((s.index for s in stage_results if not s.success), None)
    return CurriculumResult(
        run=run,
        task=task.name,
        backend=fitness.backend,
        population=search.population,
        config=config_dict,
        stages=stage_results,
        planned_stages=len(envs),
        failed_stage=failed,
        wall_time=progress_state["wall_time"] + time.perf_counter() - t0,
        compile_time=progress_state["compile_time"] + timer.seconds,
        env_steps=int(
            sum(s.generations for s in stage_results) * env_steps_per_gen
            + progress_state["retime_rollouts"] * fitness.options.episodes * task.num_steps * task.n_substeps
        ),
    )


def _refine_stage(search: _Search, knots: np.ndarray, m: Any, env: EnvParams):
    """Refine the stage's best; keep the refined knots only if they score higher and keep a success."""
    t0 = time.perf_counter()
    trace = jax.block_until_ready(search.refiner(jnp.asarray(knots), env))
    accepted = bool(trace.improved)
    if accepted:
        refined = np.asarray(trace.knots)
        m_refined = search.evaluate(jnp.asarray(refined)[None], env)
        # A success is never traded for a higher score.
        accepted = bool(m_refined.success[0]) or not bool(m.success[0])
        if accepted:
            knots, m = refined, m_refined
    info = {
        "accepted": accepted,
        "steps": len(trace.grad_norms),
        "score_before": float(trace.initial_score),
        "score_after": float(trace.score),
        "utility_before": float(trace.initial_utility),
        "utility_after": float(trace.utility),
        "smoothness_before": float(trace.initial_smoothness),
        "smoothness_after": float(trace.smoothness),
        "finite": bool(trace.finite),
        "grad_norms": np.asarray(trace.grad_norms, np.float64).tolist(),
        "scores": np.asarray(trace.scores, np.float64).tolist(),
        "surrogate": np.asarray(trace.surrogate, np.float64).tolist(),
        "time_s": time.perf_counter() - t0,
    }
    return knots, m, info


def _episode_summary(search: _Search, knots: np.ndarray, env: EnvParams, seed: int, stage: int) -> dict:
    """The best knots' robust score and success rate over a fixed draw of R perturbed episodes."""
    if not search.robust:
        return {}
    key = jax.random.fold_in(jax.random.PRNGKey(seed), 1_000_000 + stage)  # held out: not the search's draw
    em = search.evaluate_episodes(jnp.asarray(knots)[None], env, key)
    return {"robust_utility": float(em.score[0]), "success_rate": float(em.success_rate[0])}


# The curriculum and its baseline share one check (and so its compiled programs: on a GPU an MJX
# compile costs 15 to 45 s). Every argument is hashable: the task by identity, the configs by value.
_check_for = functools.lru_cache(maxsize=8)(check_lib.make_check)


def _initial_knots(knots: Any, shape: tuple[int, int]) -> np.ndarray:
    """The first stage's start ``(N, action_dim)``: the given knots, or zeros (the home pose held)."""
    if knots is None:
        return np.zeros(shape, np.float32)
    arr = np.asarray(knots, np.float32)
    if arr.shape != shape:
        raise ValueError(f"initial_knots must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("initial_knots must be finite")
    return arr


def _save(checkpointer, carry, progress_state, timer, t0) -> None:
    state = dict(progress_state)
    state["wall_time"] = progress_state["wall_time"] + time.perf_counter() - t0
    state["compile_time"] = progress_state["compile_time"] + timer.seconds
    checkpointer.save(_step_of(progress_state), carry, state)


def _step_of(progress_state) -> int:
    return (
        int(progress_state["stage"]) * 1_000_000
        + int(progress_state["generation"])
        + len(progress_state["stages"])
    )


def _stage_to_json(s: StageResult) -> dict[str, Any]:
    d = s.summary()
    d["best_knots"] = s.best_knots.tolist()
    d["initial_knots"] = s.initial_knots.tolist()
    d["best_per_generation"] = s.best_per_generation.tolist()
    d["mean_per_generation"] = s.mean_per_generation.tolist()
    d["sigma_per_generation"] = s.sigma_per_generation.tolist()
    return d


def _stage_from_json(d: dict[str, Any]) -> StageResult:
    return StageResult(
        index=d["index"],
        env=d["env"],
        generations=d["generations"],
        best_utility=d["best_utility"],
        success=d["success"],
        best_knots=np.asarray(d["best_knots"], np.float32),
        initial_knots=np.asarray(d["initial_knots"], np.float32),
        best_per_generation=np.asarray(d["best_per_generation"], np.float32),
        mean_per_generation=np.asarray(d["mean_per_generation"], np.float32),
        sigma_per_generation=np.asarray(d["sigma_per_generation"], np.float32),
        initial_utility=d["initial_utility"],
        final_position=d["final_position"],
        goal_distance=d["goal_distance"],
        uprightness=d["uprightness"],
        max_height=d["max_height"],
        diverged=d["diverged"],
        wall_time=d["wall_time_s"],
        robust_utility=d.get("robust_utility"),
        success_rate=d.get("success_rate"),
        min_uprightness=d.get("min_uprightness"),
        end_speed=d.get("end_speed"),
        body_contact_time=d.get("body_contact_time_s"),
        restarts=d.get("restarts", 0),
        refinement=d.get("refinement"),
        check=d.get("check"),
        retime=d.get("retime"),
    )


def run_curriculum(
    task: Task | str,
    config: CurriculumConfig | None = None,
    *,
    checkpoint_dir: str | Path | None = None,
    progress: Callable[[Progress], None] | None = None,
    mesh: Any = None,
    initial_knots: Any = None,
) -> CurriculumResult:
    """Solve the curriculum stage by stage (see the module docstring).

    Args:
      task: a :class:`~mjx_curriculum.tasks.Task` or its name.
      config: a :class:`CurriculumConfig` (default: its defaults).
      checkpoint_dir: if given, checkpoints go there and a run started again
        with the same config resumes from the latest one.
      progress: called on the host once per generation with a :class:`Progress`.
      mesh: a ``jax.sharding.Mesh`` with a ``"pop"`` axis for the MJX population
        (default: every device when there are several); see ``make_fitness``.
      initial_knots: ``(N, action_dim)`` where stage 0 starts instead of the
        zero knots, e.g. an earlier run's best, to go on to taller boxes.
    """
    task = tasks_lib.get(task) if isinstance(task, str) else task
    config = config or CurriculumConfig()
    envs = config.stage_envs(task)
    return _run(
        task,
        config,
        "curriculum",
        envs,
        config.generations,
        not config.continue_on_failure,
        checkpoint_dir,
        progress,
        mesh,
        initial_knots,
    )


def run_baseline(
    task: Task | str,
    config: CurriculumConfig | None = None,
    *,
    checkpoint_dir: str | Path | None = None,
    progress: Callable[[Progress], None] | None = None,
    mesh: Any = None,
) -> CurriculumResult:
    """Direct search on the target environment with the curriculum's whole budget.

    One stage of ``M x K`` generations, same population, strategy, sigma and
    seed, starting from the zero knots: the paper's comparison.
    """
    task = tasks_lib.get(task) if isinstance(task, str) else task
    config = config or CurriculumConfig()
    envs = config.stage_envs(task)
    return _run(
        task,
        config,
        "baseline",
        [envs[-1]],
        config.generations * len(envs),
        False,
        checkpoint_dir,
        progress,
        mesh,
    )
