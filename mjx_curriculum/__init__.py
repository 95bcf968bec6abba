"""mjx_curriculum: curricular policy search for box jumping with MuJoCo-MJX and CMA-ES."""

from mjx_curriculum import check, checkpoint, polish, rbf, refine, retime, robust, tasks
from mjx_curriculum.check import CheckConfig, height_sweep, knot_sweep, make_check
from mjx_curriculum.config import STRATEGIES, CurriculumConfig, EnvAxis, default_population
from mjx_curriculum.curriculum import request_stop, run_baseline, run_curriculum, stopped_result
from mjx_curriculum.fitness import (
    DIVERGED_UTILITY,
    EpisodeMetrics,
    Fitness,
    FitnessOptions,
    Metrics,
    default_backend,
    make_fitness,
)
from mjx_curriculum.options import NATIVE_ITERATIONS
from mjx_curriculum.polish import PolishConfig
from mjx_curriculum.rbf import RBFBasis, decode, interpolation_matrix, make_basis
from mjx_curriculum.refine import RefineConfig, RefineTrace, make_refiner
from mjx_curriculum.results import CurriculumResult, Progress, StageResult
from mjx_curriculum.tasks import EnvParams, Task, with_box_height, with_env

__version__ = "0.1.0"

__all__ = [
    "DIVERGED_UTILITY",
    "NATIVE_ITERATIONS",
    "STRATEGIES",
    "CheckConfig",
    "CurriculumConfig",
    "CurriculumResult",
    "EnvAxis",
    "EnvParams",
    "EpisodeMetrics",
    "Fitness",
    "FitnessOptions",
    "Metrics",
    "PolishConfig",
    "Progress",
    "RBFBasis",
    "RefineConfig",
    "RefineTrace",
    "StageResult",
    "Task",
    "check",
    "checkpoint",
    "decode",
    "default_backend",
    "default_population",
    "height_sweep",
    "interpolation_matrix",
    "knot_sweep",
    "make_basis",
    "make_check",
    "make_fitness",
    "make_refiner",
    "polish",
    "rbf",
    "refine",
    "request_stop",
    "retime",
    "robust",
    "run_baseline",
    "run_curriculum",
    "stopped_result",
    "tasks",
    "with_box_height",
    "with_env",
]
