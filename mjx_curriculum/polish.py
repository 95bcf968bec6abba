"""Polish a solved jump before a failed step is tried again (``CurriculumConfig.polish_failed``).

A jump that lands on one box height only is a poor start for the next box: a few millimetres
more and the same knots miss (docs/RESULTS.md, "which jumps carry to the next box"). When a stage
fails after a solved one, the curriculum can first *polish* the solved stage's best: a short
search at the solved environment itself, started at that best with a small step size, that
maximises the mean utility over perturbed copies of the environment (box heights within
``height_noise``) while keeping the nominal jump a success (``FitnessOptions.robust_gate``: a
member that fails the solved box ranks below every member that passes it, so the polish never
trades the jump for a motion that fares better on average and lands nowhere). The failed
environment is then tried again from the polished jump, before any split of the step.

The polish is a one-stage run of its own (:func:`polish_run_config` is its configuration): a
population, fitness and compiled program of its own (on MJX one more compile), checkpointed in its
own folder beside the run's, so a stop during the polish resumes inside it.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

__all__ = ["PolishConfig", "checkpoint_folder", "polish_run_config"]


def checkpoint_folder(run_folder: str | Path, k: int) -> Path:
    """Where the k-th polish of the run checkpointed in ``run_folder`` keeps its checkpoints: a
    sibling, ``<run_folder>_polish<k>`` (e.g. ``checkpoints/curriculum_polish0``)."""
    run_folder = Path(run_folder)
    return run_folder.parent / f"{run_folder.name}_polish{k}"


@dataclasses.dataclass(frozen=True)
class PolishConfig:
    """How a solved stage's best is polished before a failed step is retried.

    The defaults are those of the gated polish in docs/RESULTS.md ("a gated polish, then smaller
    steps"), which carried a jump one to two boxes further.

    Attributes:
      limit: how many polishes the run may make in all (each solved stage is polished at most once).
      generations: generations of the polish.
      population: members per generation of the polish.
      sigma: the polish's initial step size, knot units (rad for the Laikago): small, so that the
        search stays near the jump it polishes.
      sigma_max: the polish's largest step size, knot units; ``None`` leaves it unbounded.
      episodes: perturbed episodes per member (R; the gate adds the nominal one).
      height_noise: the episodes' box heights are the solved stage's +- this, m.
    """

    limit: int = 2
    generations: int = 80
    population: int = 64
    sigma: float = 0.003
    sigma_max: float | None = 0.01
    episodes: int = 4
    height_noise: float = 0.0125

    def __post_init__(self):
        for name in ("limit", "generations", "episodes"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"polish {name} must be an integer >= 1, got {value!r}")
        if not isinstance(self.population, int) or isinstance(self.population, bool) or self.population < 2:
            raise ValueError(f"polish population must be an integer >= 2, got {self.population!r}")
        if not (isinstance(self.sigma, (int, float)) and math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"polish sigma must be > 0, got {self.sigma!r}")
        if self.sigma_max is not None and not (
            isinstance(self.sigma_max, (int, float))
            and math.isfinite(self.sigma_max)
            and self.sigma_max >= self.sigma
        ):
            raise ValueError(f"polish sigma_max must be >= sigma ({self.sigma}), got {self.sigma_max!r}")
        if not (
            isinstance(self.height_noise, (int, float))
            and math.isfinite(self.height_noise)
            and self.height_noise > 0
        ):
            raise ValueError(f"polish height_noise must be > 0 (m), got {self.height_noise!r}")


def polish_run_config(config: Any, polish: PolishConfig) -> Any:
    """The configuration of a polish run inside a run with ``config`` (a ``CurriculumConfig``).

    The run's strategy, seed, restarts, retiming and fitness options are kept; the polish's
    population, generations and step sizes replace the run's, its fitness gets ``polish.episodes``
    episodes with ``polish.height_noise`` and the gate, it runs all its generations (a solved
    stage is solved from the start), and it neither splits, polishes, refines nor checks. It
    checkpoints every ``config.checkpoint_every`` generations (10 when unset).
    """
    options = dataclasses.replace(
        config.fitness_options,
        episodes=polish.episodes,
        height_noise=polish.height_noise,
        robust_gate=True,
    )
    return dataclasses.replace(
        config,
        generations=polish.generations,
        population=polish.population,
        sigma=polish.sigma,
        sigma_max=polish.sigma_max,
        sigma_min=min(config.sigma_min, polish.sigma),
        restart_sigma=None,
        stop_when_solved=False,
        continue_on_failure=False,
        # Checkpoints inside the polish too (it runs all its generations): every 10 unless set.
        checkpoint_every=config.checkpoint_every or 10,
        split_failed=0,
        split_min_step=0.0,
        backtrack=0,
        polish_failed=None,
        refine=None,
        check=None,
        fitness_options=options,
    )
