"""The compiled search of one run: stage start, a chunk of generations, the best member's metrics.

Internal to :mod:`mjx_curriculum.curriculum`, which drives it stage by stage. One jitted
program advances the search by ``chunk`` generations (a ``lax.scan`` whose body asks, evaluates
the whole population in one fitness call, and tells); the stage's environment and the number of
active generations are traced arguments, so a curriculum compiles it once. evosax minimises, so it
is told ``-utility``.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_curriculum import fitness as fitness_lib
from mjx_curriculum import refine as refine_lib
from mjx_curriculum import robust as robust_lib
from mjx_curriculum import sharding
from mjx_curriculum.check import replay_options
from mjx_curriculum.config import STRATEGIES, CurriculumConfig
from mjx_curriculum.results import Progress
from mjx_curriculum.tasks import EnvParams, Task

__all__ = ["CompileTimer", "Search", "episode_summary", "host", "refine_stage", "tracks_progress"]


class Search:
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
        # The C replay that gates success (config.replay_gate); the native backend is that replay
        # unless the replay runs another solver cap (config.replay_iterations).
        self.replay = None
        if config.replay_gate and (fitness.backend != "native" or config.replay_iterations is not None):
            options = replay_options(fitness.options, config.replay_iterations)
            native = fitness_lib.make_fitness(task, config.num_points, "native", options=options)
            self.replay = jax.jit(native.metrics)
        self.replay_refusals = 0  # successes on the run's backend that the replay refused, in all
        self.refiner = None
        # Scored by this run's own fitness, so the guard compares like with like.
        if config.refine is not None:
            self.refiner = jax.jit(
                refine_lib.make_refiner(
                    task, config.num_points, config.refine, config.fitness_options, scoring=fitness
                )
            )

    def judge(self, knots: jax.Array, env: EnvParams) -> fitness_lib.Metrics:
        """``evaluate(knots, env)``, with ``success`` gated on the C replay (``config.replay_gate``).

        Args:
          knots: ``(B, N, action_dim)`` knots, rad.
          env: the environment.

        Returns:
          The run's backend's metrics of each member; with a gate, a member
          succeeds only if its replay in C MuJoCo succeeds too. The batch is
          replayed only if some member succeeds on the run's backend (one shape,
          one compile). Refusals are added to ``replay_refusals``.
        """
        m = self.evaluate(knots, env)
        if self.replay is None:
            return m
        ok = np.asarray(m.success, bool)
        if not ok.any():
            return m
        gated = ok & np.asarray(self.replay(knots, env).success, bool)
        self.replay_refusals += int(ok.sum() - gated.sum())
        return m._replace(success=gated)

    def _start(self, key: jax.Array, mean: jax.Array, covariance: tuple, has_previous: jax.Array) -> Any:
        """A fresh strategy state at ``mean``; with ``keep_covariance``, ``covariance`` = (C, B, D) carries over."""
        state = self.strategy.init(key, mean, self.params)
        if self.config.keep_covariance and hasattr(state, "C"):
            keep = lambda new, old: jnp.where(has_previous, old.astype(new.dtype), new)  # noqa: E731
            c, b, d = covariance
            state = state.replace(C=keep(state.C, c), B=keep(state.B, b), D=keep(state.D, d))
        # Strongly typed, as a carry restored from a checkpoint is and as the generations' scan
        # returns it: one signature for every chunk, so nothing is compiled again after a resume,
        # a new stage or a stage's first chunk.
        return jax.tree.map(lambda v: v.astype(v.dtype), state)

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
            from_start = self.config.restart_from == "start"
            tol = self.config.restart_tol
            if tracks_progress(self.config):
                # Patience counts the generations since the best of this attempt last rose by more
                # than ``restart_tol``: a search creeping up a local optimum is restarted too, and an
                # attempt from the start still climbing toward the stage's best is not cut short.
                ref = carry["patience_ref"]
                progressed = utility[best] > ref + tol
                stall = jnp.where(progressed, 0, carry["stall"] + 1)
                ref = jnp.where(progressed, utility[best], ref)
            if self.config.restart_patience is not None:
                # A stagnating search starts again around the best it found (it may have drifted
                # away), or from the stage's start: a fresh attempt that leaves a local optimum.
                restart = stall >= self.config.restart_patience
                anchor = carry["start_x"] if from_start else best_x
                # A key of its own, derived so that runs without restarts keep their random stream.
                fresh = self.strategy.init(jax.random.fold_in(k_tell, 1), anchor, self.restart_params)
                new_state = jax.tree.map(
                    lambda f, s: jnp.where(restart, f, s).astype(s.dtype), fresh, new_state
                )
                stall = jnp.where(restart, 0, stall)
                restarts = restarts + restart.astype(jnp.int32)
                if tracks_progress(self.config):
                    # From the start: a new attempt with no best yet. From the best: that best.
                    stage_best = jnp.maximum(carry["best_utility"], utility[best])
                    ref = jnp.where(restart, -jnp.inf if from_start else stage_best, ref)
            new = {
                **carry,
                "key": key,
                "es": new_state,
                "best_x": best_x,
                "best_utility": jnp.where(improved, utility[best], carry["best_utility"]),
                "stall": stall,
                "restarts": restarts,
            }
            if tracks_progress(self.config):
                new["patience_ref"] = ref
            is_active = i < active
            carry = jax.tree.map(lambda u, v: jnp.where(is_active, u, v), new, carry)
            stats = (utility[best], jnp.mean(utility), jnp.mean(carry["es"].std))
            jax.debug.callback(report, stage, start + i, stats[0], stats[1], carry["best_utility"], is_active)
            return carry, stats

        return jax.lax.scan(generation, carry, jnp.arange(chunk))


def tracks_progress(config: CurriculumConfig) -> bool:
    """Whether the carry holds ``patience_ref``, the utility that the patience measures progress from
    (not needed by the default rule, so older checkpoints keep their carry's shape)."""
    return config.restart_from == "start" or config.restart_tol > 0


class _Host:
    """Host-side state that the progress callback reads: set by the driver around a run."""

    def __init__(self):
        self.progress: Callable[[Progress], None] | None = None
        self.solved = 0  # stages of this run solved so far, for the progress reports
        # A stop request (request_stop, or Ctrl-C that lands inside the progress callback): raised
        # inside XLA it would surface as a runtime error with the chunk half done; instead it is
        # noted and raised as KeyboardInterrupt once the chunk is saved.
        self.interrupted = False


host = _Host()


def _report(run, total, stage, generation, best, mean, best_so_far, active) -> None:
    callback = host.progress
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
        solved_stages=host.solved,
    )
    try:
        callback(progress)
    except KeyboardInterrupt:
        host.interrupted = True


class CompileTimer:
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


def refine_stage(search: Search, knots: np.ndarray, m: Any, env: EnvParams):
    """Refine the stage's best; keep the refined knots only if they score higher and keep a success."""
    t0 = time.perf_counter()
    trace = jax.block_until_ready(search.refiner(jnp.asarray(knots), env))
    accepted = bool(trace.improved)
    if accepted:
        refined = np.asarray(trace.knots)
        m_refined = search.judge(jnp.asarray(refined)[None], env)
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


def episode_summary(search: Search, knots: np.ndarray, env: EnvParams, seed: int, stage: int) -> dict:
    """The best knots' robust score and success rate over a fixed draw of R perturbed episodes."""
    if not search.robust:
        return {}
    key = jax.random.fold_in(jax.random.PRNGKey(seed), 1_000_000 + stage)  # held out: not the search's draw
    em = search.evaluate_episodes(jnp.asarray(knots)[None], env, key)
    # The perturbed episodes' aggregate, without robust_gate's offset: the stage's success says the rest.
    score = robust_lib.aggregate(em.utility, search.fitness.options)
    return {"robust_utility": float(score[0]), "success_rate": float(em.success_rate[0])}
