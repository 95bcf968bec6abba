"""A run's configuration: the curriculum, the search and the fitness options, validated.

:class:`CurriculumConfig` is everything that defines a run and its checkpoint fingerprint;
:class:`EnvAxis` interpolates a further environment field (friction, force limits) across the
stages beside the box height.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import evosax.algorithms as ea
import numpy as np

from mjx_curriculum import check as check_lib
from mjx_curriculum import fitness as fitness_lib
from mjx_curriculum import polish as polish_lib
from mjx_curriculum import refine as refine_lib
from mjx_curriculum import robust as robust_lib
from mjx_curriculum.tasks import EnvParams, Task

__all__ = [
    "ENV_FIELDS",
    "RESTART_FROM",
    "SOLVED_CHECK_EVERY",
    "STRATEGIES",
    "CurriculumConfig",
    "EnvAxis",
    "default_population",
]

STRATEGIES: dict[str, type] = {
    "CMA_ES": ea.CMA_ES,
    "Sep_CMA_ES": ea.Sep_CMA_ES,
    "SNES": ea.SNES,
}

ENV_FIELDS = tuple(f.name for f in dataclasses.fields(EnvParams))


# Without checkpoint_every, how often stop_when_solved looks at the stage's best: one look (a
# single rollout) per 10 generations costs little beside the 10 generations' rollouts.
SOLVED_CHECK_EVERY = 10

# Where a restart on stagnation puts the strategy's mean (CurriculumConfig.restart_from).
RESTART_FROM = ("best", "start")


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
      generations: K, generations per stage (the baseline gets M x K, or more with
        ``split_failed``, ``backtrack`` and ``polish_failed``: :meth:`baseline_generations`).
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
        compiled chunk); default K (one chunk per stage), or
        ``SOLVED_CHECK_EVERY`` (10) with ``stop_when_solved``.
      stop_when_solved: end a stage at the first look where its best member is a
        success, instead of running all K generations: one look before the
        first generation (a warm start that already succeeds runs none), then one
        at each chunk boundary (every ``checkpoint_every`` generations); the
        baseline likewise stops once solved. Measures time to solve; the stage's
        ``generations`` is what ran (0 for a start that succeeded). A look that
        scores the best lower than the search's batch did keeps the lower score
        (an MJX outlier; ``mjx_curriculum.curriculum``, the stage's ``rescores``).
      restart_patience: restart the strategy (see the module docstring) after
        this many generations without a better best member; default none
        (never). The stage's generation budget is unchanged.
      restart_sigma: step size of a restart, knot units; default ``sigma``.
      restart_from: where a restart puts the strategy's mean: ``"best"``
        (default; the stage's best member so far) or ``"start"`` (the stage's
        own start, its warm start or that start's best retiming: each restart
        is then a fresh attempt from there, so a stage whose best is a local
        optimum, e.g. lying on the box, is not restarted inside it), and
        ``restart_patience`` then counts the generations since the attempt's
        own best improved. The stage's best so far is kept either way.
      restart_tol: utility by which the best must rise for the patience to
        start again (default 0: any rise); with it, a search that creeps up a
        local optimum by small steps is restarted too.
      retime: at each stage start, also evaluate the warm start run 1 to
        ``retime`` knot intervals (``T / N`` each) earlier or later
        (``mjx_curriculum.retime``), in one batch, and start the strategy at
        the best of them; 0 (default) is off. Costs one batch of
        ``2 (N - 1) retime - retime (retime + 1)`` extra rollouts (times the
        episodes) a stage: 160 for N = 20 and retime 5; counted in ``env_steps``.
      retime_failed: with ``retime``, a stage whose best is not a success
        retimes that best the same way before it is scored (one more batch,
        counted in ``env_steps``): the retiming that succeeds with the highest
        objective replaces it, or, if none succeeds, the highest-scoring one
        if it beats the best. Off by default; the baseline gets the same rule.
      split_failed: how many times in all the run may split a failed step
        (0, the default, is off): when a stage fails after a solved one, a
        stage at the midpoint of the two environments is inserted, started
        from the solved stage's best, and then the failed environment is tried
        again from the inserted stage's best (an inserted stage that fails is
        split the same way). Each inserted stage and each retry gets K
        generations, so the baseline's budget grows to ``(M + split_failed) x K``
        generations: never less than the curriculum may spend.
      split_min_step: the smallest step a split may insert, in the units of
        the environment's fields (metres for the box height): a failed step
        is split only while the inserted stage would lie at least this far
        from the last solved one in some field (half the gap). 0 (default)
        splits down to a millimetre; a floor keeps a run from spending its
        splits on steps too small to change the start.
      backtrack: how many times in all the run may back up (0, the default, is
        off): when a stage fails and neither a polish nor a split recovers it
        (``polish_failed``, ``split_failed``), the run would end; instead it
        goes back to the last stage whose jump a search found (past stages
        solved by their start alone, which carried the jump before them on),
        solves that box again from that stage's own start by a fresh search
        whose best must be one of its sampled members (not its start: so not
        the jump that led to the failure), solves the boxes solved since again
        from the new jump, and tries the failed box again. A redo that fails is
        never polished or split: it goes one jump further back (one more
        backtrack), to the stage whose jump the redone stage started from,
        and solves the boxes from there again (from its own start when there
        is no jump further back). Each stage a backtrack inserts gets K
        generations; a backtrack inserts at most ``M + split_failed + 1``
        stages (the redo, one per box solved by then, the retry), so the
        baseline's budget grows by that many stages' K for each. It changes
        nothing before the point where the run would have ended, so a finished
        run may be resumed with more (the checkpoint ignores it).
      polish_failed: a :class:`~mjx_curriculum.polish.PolishConfig`: when a
        stage fails after a solved one, the solved stage's best is first
        polished at its own environment (a short search for a jump that also
        lands on nearby boxes, gated on the solved box; :mod:`mjx_curriculum.polish`)
        and the failed environment is tried again from the polished jump, with
        K generations; a split comes after that only if the retry fails too.
        Each solved stage is polished at most once, up to ``limit`` polishes a
        run. Default none (off). The baseline gets no polish (it has no solved
        stage to polish); each polish's rollouts count in ``env_steps``.
      refine: a :class:`~mjx_curriculum.refine.RefineConfig` to refine each
        stage's best by gradient ascent after CMA-ES; default none (off).
      replay_gate: a stage (and the baseline) counts as solved only if its best
        also succeeds when its knots are replayed in C MuJoCo (float64, the
        native backend) in the stage's environment: an MJX run then moves on
        only from jumps that a viewer of the result in MuJoCo sees succeed, not
        from a float32 rollout's luck. Each evaluation that decides success
        (the looks, the stage's result, a failed best's retimings, a polish's
        and a refinement's acceptance) is gated; the search's own ranking is
        not. Costs one C rollout per look whose best succeeds on the run's
        backend. A no-op on the native backend, whose scores are that replay,
        unless ``replay_iterations`` is set. Off by default; refusals are
        counted in each stage's ``replay_refusals``.
      replay_iterations: the Newton iteration cap of C MuJoCo in the replays
        (the gate's and the check's); default none: the run's own C solver
        settings (``fitness_options.iterations``, else
        ``fitness_options.native_iterations``, 20, converged on the Laikago's
        box contacts, where the scene's 4 are not: ``docs/RESULTS.md``). With
        the gate on, it is part of the checkpoint fingerprint; unset, older
        run folders resume.
      check: a :class:`~mjx_curriculum.check.CheckConfig`: each stage's best
        (and the baseline's) is replayed in C MuJoCo and rolled out in
        perturbed episodes, and the outcome reported; default none (off). It
        measures only: the search and the checkpoint fingerprint ignore it.
      fitness_options: a :class:`~mjx_curriculum.FitnessOptions`.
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
    restart_from: str = "best"
    restart_tol: float = 0.0
    retime: int = 0
    retime_failed: bool = False
    split_failed: int = 0
    split_min_step: float = 0.0
    backtrack: int = 0
    polish_failed: polish_lib.PolishConfig | None = None
    refine: refine_lib.RefineConfig | None = None
    replay_gate: bool = False
    replay_iterations: int | None = None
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
        if self.restart_from not in RESTART_FROM:
            raise ValueError(f"unknown restart_from {self.restart_from!r}; valid: {', '.join(RESTART_FROM)}")
        if not (math.isfinite(self.restart_tol) and self.restart_tol >= 0):
            raise ValueError(f"restart_tol must be finite and >= 0, got {self.restart_tol}")
        if not isinstance(self.retime, int) or isinstance(self.retime, bool) or self.retime < 0:
            raise ValueError(f"retime must be an integer >= 0, got {self.retime!r}")
        if not isinstance(self.replay_gate, bool):
            raise ValueError(f"replay_gate must be a bool, got {self.replay_gate!r}")
        ri = self.replay_iterations
        if ri is not None and (not isinstance(ri, int) or isinstance(ri, bool) or ri < 1):
            raise ValueError(f"replay_iterations must be None or an integer >= 1, got {ri!r}")
        if not isinstance(self.retime_failed, bool):
            raise ValueError(f"retime_failed must be a bool, got {self.retime_failed!r}")
        if (
            not isinstance(self.split_failed, int)
            or isinstance(self.split_failed, bool)
            or self.split_failed < 0
        ):
            raise ValueError(f"split_failed must be an integer >= 0, got {self.split_failed!r}")
        if (
            isinstance(self.split_min_step, bool)
            or not isinstance(self.split_min_step, (int, float))
            or not (math.isfinite(self.split_min_step) and self.split_min_step >= 0)
        ):
            raise ValueError(f"split_min_step must be finite and >= 0, got {self.split_min_step!r}")
        if self.retime > self.num_points - 2:
            raise ValueError(
                f"retime must be at most num_points - 2 = {self.num_points - 2} (the first and last "
                f"knots are kept), got {self.retime}"
            )
        if not isinstance(self.backtrack, int) or isinstance(self.backtrack, bool) or self.backtrack < 0:
            raise ValueError(f"backtrack must be an integer >= 0, got {self.backtrack!r}")
        if self.polish_failed is not None:
            if not isinstance(self.polish_failed, polish_lib.PolishConfig):
                raise ValueError(f"polish_failed must be a PolishConfig or None, got {self.polish_failed!r}")
            try:  # the polish's own run must be a valid configuration too
                polish_lib.polish_run_config(self, self.polish_failed)
            except ValueError as e:
                raise ValueError(f"polish_failed: {e}") from None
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

    def chunk(self, generations: int) -> int:
        """Generations per compiled chunk of a stage of ``generations``: checkpoints and the
        ``stop_when_solved`` check fall between chunks."""
        default = SOLVED_CHECK_EVERY if self.stop_when_solved else generations
        return min(self.checkpoint_every or default, generations)

    def baseline_generations(self, task: Task) -> int:
        """The direct baseline's budget: never less than the curriculum may spend.

        ``(M + S + B (M + S + 1)) x K`` generations for ``split_failed`` S and ``backtrack`` B;
        with ``polish_failed``, ``limit`` more retries of K generations and, for each polish, as
        many generations as its rollouts would buy at the run's population.
        """
        planned = len(self.stage_envs(task)) + self.split_failed
        stages = planned + self.backtrack * (planned + 1)
        if self.polish_failed is None:
            return self.generations * stages
        p = self.polish_failed
        per_member = robust_lib.rollouts_per_member(self.fitness_options)
        polish_options = polish_lib.polish_run_config(self, p).fitness_options
        polish_rollouts = p.generations * p.population * robust_lib.rollouts_per_member(polish_options)
        per_polish = math.ceil(polish_rollouts / (self.resolved_population(task) * per_member))
        return self.generations * (stages + p.limit) + p.limit * per_polish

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
        options = dict(d.get("fitness_options", {}))
        # Folders written before native_iterations existed ran C MuJoCo at the scene's cap.
        options.setdefault("native_iterations", None)
        d["fitness_options"] = fitness_lib.FitnessOptions(**options)
        if d.get("refine") is not None:
            d["refine"] = refine_lib.RefineConfig(**d["refine"])
        if d.get("polish_failed") is not None:
            d["polish_failed"] = polish_lib.PolishConfig(**d["polish_failed"])
        if d.get("check") is not None:
            d["check"] = check_lib.CheckConfig(**d["check"])
        if d.get("heights") is not None:
            d["heights"] = tuple(d["heights"])
        return cls(**d)
