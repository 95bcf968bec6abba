"""What a run reports: per-generation progress, each stage's result and the whole run's.

Every result round-trips through JSON (:meth:`StageResult.to_json`, :meth:`StageResult.from_json`):
the checkpoint keeps finished stages that way, and ``metrics.json`` holds their summaries.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np

__all__ = ["CurriculumResult", "Progress", "StageResult"]

_ARRAYS = (
    "best_knots",
    "initial_knots",
    "best_per_generation",
    "mean_per_generation",
    "sigma_per_generation",
)
# A stopped run's stage-in-flight fields that go to best_knots.npz, not metrics.json.
_STOPPED_ARRAYS = ("best_per_generation", "best_knots")
# Fields whose name in metrics.json carries its unit.
_JSON_NAMES = {"wall_time": "wall_time_s", "body_contact_time": "body_contact_time_s"}


class Progress(NamedTuple):
    """One generation's report to the host, for progress bars."""

    run: str  # "curriculum", "baseline" or "polish"
    stage: int  # a polish's: the stage whose best it polishes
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
    # Looks (stop_when_solved) that scored the best so far lower than the search's batch had and
    # kept the lower score (mjx_curriculum.curriculum); 0 on the native backend.
    rescores: int = 0
    # Successes on the run's backend that the C replay refused (CurriculumConfig.replay_gate).
    replay_refusals: int = 0
    refinement: dict[str, Any] | None = None  # what gradient refinement did (CurriculumConfig.refine)
    check: dict[str, Any] | None = None  # replay and perturbed episodes (CurriculumConfig.check)
    retime: dict[str, Any] | None = None  # how the stage's start was retimed (CurriculumConfig.retime)
    final_retime: dict[str, Any] | None = None  # a failed best's retiming (CurriculumConfig.retime_failed)
    # Which of the configured stages this one attempted (its index in the run's list of environments);
    # None for a stage that a split inserted (CurriculumConfig.split_failed).
    planned: int | None = None
    # The earlier stage whose box this one solves again after a backtrack (CurriculumConfig.backtrack),
    # from that stage's start; None for every other stage.
    redo_of: int | None = None

    def summary(self) -> dict[str, Any]:
        """Every field but the arrays, under its ``metrics.json`` name (times in ``*_s``)."""
        return {
            _JSON_NAMES.get(f.name, f.name): getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name not in _ARRAYS
        }

    def to_json(self) -> dict[str, Any]:
        """:meth:`summary` plus the knots and learning curves, as lists (what a checkpoint keeps)."""
        d = self.summary()
        for name in _ARRAYS:
            d[name] = getattr(self, name).tolist()
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> StageResult:
        """The inverse of :meth:`to_json`; fields added since read their defaults from older files."""
        kwargs = {}
        for f in dataclasses.fields(cls):
            key = _JSON_NAMES.get(f.name, f.name)
            if key in d:
                kwargs[f.name] = np.asarray(d[key], np.float32) if f.name in _ARRAYS else d[key]
        if "planned" not in d:  # written before splits existed: every stage was the configured one
            kwargs["planned"] = kwargs["index"]
        return cls(**kwargs)


def env_steps(
    progress: dict[str, Any], generations: int, population: int, episodes: int, rollout_steps: int
) -> int:
    """Physics steps a run took: ``generations`` of the population's rollouts (``episodes`` each),
    the rollouts beyond them that its progress record counts (retimed starts, scored with the
    objective's episodes; a failed best's retimings, one episode each) and its polishes' steps."""
    rollouts = (
        generations * population * episodes
        + progress.get("retime_rollouts", 0) * episodes
        + progress.get("nominal_rollouts", 0)
    )
    polishes = sum(int(p["env_steps"]) for p in progress.get("polishes", []))
    return int(rollouts * rollout_steps) + polishes


@dataclasses.dataclass
class CurriculumResult:
    """A whole run: the stages done, where it stopped, and its timing."""

    run: str
    task: str
    backend: str
    population: int
    config: dict[str, Any]
    stages: list[StageResult]
    planned_stages: int  # the configured stages; splits (CurriculumConfig.split_failed) add to these
    # The first stage whose best member failed and whose environment no later stage solved (a split's
    # retry can solve it); None when there is none.
    failed_stage: int | None
    wall_time: float
    compile_time: float
    env_steps: int
    # The stage in flight when a stop (request_stop, Ctrl-C) ended the run before its end: what its
    # checkpoint held (see ``from_progress``); None for a run that ended.
    stopped: dict[str, Any] | None = None
    # The polishes of solved stages before a failed step's retry (CurriculumConfig.polish_failed), in
    # order: what each did, and its ``knots`` (N, action_dim), where the retry started.
    polishes: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    @property
    def solved(self) -> bool:
        """The last configured stage ran and succeeded."""
        return (
            bool(self.stages)
            and self.stages[-1].success
            and self.stages[-1].planned == self.planned_stages - 1
        )

    @property
    def best_knots(self) -> np.ndarray:
        return self.stages[-1].best_knots

    @staticmethod
    def first_unrecovered_failure(stages: list[StageResult]) -> int | None:
        """The index of the first failed stage whose environment no later stage solved, or None."""
        for i, s in enumerate(stages):
            if not s.success and not any(t.success and t.env == s.env for t in stages[i + 1 :]):
                return s.index
        return None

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
            "polishes": [{k: v for k, v in p.items() if k != "knots"} for p in self.polishes],
            "stopped": None
            if self.stopped is None
            else {k: v for k, v in self.stopped.items() if k not in _STOPPED_ARRAYS},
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
        for k, p in enumerate(self.polishes):
            out[f"polish{k}_knots"] = np.asarray(p["knots"], np.float32)
        if self.stopped is not None:
            out["stopped_best_per_generation"] = np.asarray(self.stopped["best_per_generation"], np.float32)
            if self.stopped.get("best_knots") is not None:
                out["stopped_best_knots"] = np.asarray(self.stopped["best_knots"], np.float32)
        return out

    @classmethod
    def from_progress(
        cls,
        progress: dict[str, Any],
        *,
        run: str,
        task: str,
        backend: str,
        population: int,
        config: dict[str, Any],
        planned_stages: int,
        stage_generations: int,
        rollout_steps: int,
        episodes: int = 1,
    ) -> CurriculumResult:
        """What a checkpoint's progress record (``checkpoint.read_progress``) says a run has done.

        A run stopped before its end keeps its finished stages and, in ``stopped``, the stage in
        flight: ``stage``, ``env``, ``planned``, ``redo_of``, ``generation`` (run by the last save),
        ``generations`` (the stage's budget), ``best_utility`` (its best so far, counting its start),
        ``initial_utility``, ``restarts`` and ``best_per_generation`` (:func:`mjx_curriculum.stopped_result`
        adds ``best_knots`` from the checkpoint's carry). A run stopped inside a polish
        (``CurriculumConfig.polish_failed``) has the retry that follows it in flight, at generation 0,
        and ``polishing``: which solved stage is polished after which failed one.

        Args:
          progress: the progress record.
          run, task, backend, population, config: as the finished run's result holds them.
          planned_stages: the configured stages.
          stage_generations: a stage's generation budget (the baseline's: its whole budget).
          rollout_steps: physics steps of one rollout (``task.num_steps * task.n_substeps``).
          episodes: rollouts per member (``robust.rollouts_per_member``: R, plus the gate's nominal one).
        """
        stages = [StageResult.from_json(s) for s in progress["stages"]]
        stopped = None
        generations = sum(s.generations for s in stages)
        polishing = progress.get("polishing")
        if not progress["done"] and polishing is not None:
            stage = int(progress["stage"]) + 1  # the failed stage is finished; its retry is next
            entry = progress["schedule"][stage]
            stopped = {
                "stage": stage,
                "env": dict(entry["env"]),
                "planned": entry["planned"],
                "generation": 0,
                "generations": int(stage_generations),
                "best_utility": None,
                "initial_utility": None,
                "restarts": 0,
                "best_per_generation": [],
                "polishing": dict(polishing),
            }
        elif not progress["done"]:
            stage = int(progress["stage"])
            entry = progress["schedule"][stage]
            best = [float(v) for v in progress["best"]]
            initial = progress["initial_utility"]
            # A redo's start is not one of its candidates (CurriculumConfig.backtrack).
            candidates = best if entry.get("redo_of") is not None else [initial, *best]
            finite = [v for v in candidates if v is not None and np.isfinite(v)]
            stopped = {
                "stage": stage,
                "env": dict(entry["env"]),
                "planned": entry["planned"],
                "redo_of": entry.get("redo_of"),
                "generation": int(progress["generation"]),
                "generations": int(stage_generations),
                "best_utility": max(finite) if finite else None,
                "initial_utility": initial,
                "restarts": int(progress.get("restarts", 0)),
                "best_per_generation": best,
            }
            generations += int(progress["generation"])
        return cls(
            run=run,
            task=task,
            backend=backend,
            population=population,
            config=config,
            stages=stages,
            planned_stages=planned_stages,
            failed_stage=cls.first_unrecovered_failure(stages),
            wall_time=float(progress["wall_time"]),
            compile_time=float(progress["compile_time"]),
            env_steps=env_steps(progress, generations, population, episodes, rollout_steps),
            stopped=stopped,
            polishes=list(progress.get("polishes", [])),
        )
