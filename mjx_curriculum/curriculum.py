"""Curricular policy search (paper, section II) and the direct baseline.

The curriculum is a list of M environments interpolated from the base task
(flat ground) to the target (the tallest box). Stage 0 starts an evosax
strategy at the zero knots (the home pose held) or at ``initial_knots``; every later stage starts it
with its mean at the previous stage's best member and sigma reset to
``config.sigma`` (``keep_covariance`` carries CMA-ES's covariance over). A stage
fails when its best member is not a success; the run then stops unless
``continue_on_failure``, or, with ``split_failed``, splits the failed step: a
stage halfway between the last solved environment and the failed one is
inserted, started from the solved stage's best, and the failed environment is
tried again from the inserted stage's best. With ``polish_failed`` a failed step is first
tried again from the last solved stage's best after a short search polishes it at its own box
(:mod:`mjx_curriculum.polish`); a split follows only if that retry fails too. With
``backtrack``, a failure that nothing else recovers does not end the run: the last box whose jump
a search found is solved again from its stage's start, the boxes since from the new jump, and the
failed box is retried (a failed redo goes one jump further back; :func:`_backtrack`). With
``restart_patience`` the strategy restarts inside a stage whenever its best has not improved for that many generations: mean at
the stage's best member, step size back to ``restart_sigma`` (default
``sigma``), covariance the identity, a fresh key; with ``restart_from="start"``
the mean goes back to the stage's start instead (a fresh attempt: a best that is a
local optimum is not where it starts again). The baseline uses the same
rule, and neither run gets more generations for it. With ``retime`` each
stage's start is the best of its warm start and the warm start's retimings
(``mjx_curriculum.retime``: the same knots run up to ``retime`` knot intervals
earlier or later), evaluated in one batch; with ``retime_failed`` too a stage whose best fails
retimes that best once more before it is scored. With ``refine`` each
stage's best is then refined by gradient ascent through MJX
(``mjx_curriculum.refine``); the refined knots replace it only if they score
higher and keep a success a success.

A stage's best so far is kept with the utility that the search's batch gave
it. With ``stop_when_solved`` the best is also evaluated alone at each look,
and that evaluation decides the stage. On MJX a chaotic jump's two scores can
differ by hundreds (float32, a batch of one against one of thousands: a
lucky outlier of a single generation). A look that scores the best lower than
the batch did keeps the lower score, so the search's later members can
replace it. Without that, a stage could end after hundreds of generations still
holding a best that no single evaluation accepts. The native backend repeats
its scores exactly and never rescores; a robust objective (perturbed
episodes) is not the look's nominal utility and is never rescored either.

With ``replay_gate`` a success on MJX counts only if the same knots also
succeed replayed in C MuJoCo (``Search.judge``): every evaluation that decides
a stage (its looks, its result, a failed best's retimings, a refinement's
acceptance) is gated, and each refusal is counted in the stage's
``replay_refusals``. The search's ranking stays on the run's backend.

Compilation: one jitted program advances the search by ``chunk`` generations
(:mod:`mjx_curriculum.search`). The stage's environment and the number of active
generations are traced arguments, so the driver below runs that single compiled
program stage after stage: one compilation per curriculum, tested. The driver
checkpoints between chunks. The run's configuration is :mod:`mjx_curriculum.config`,
its results :mod:`mjx_curriculum.results`.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_curriculum import check as check_lib
from mjx_curriculum import checkpoint as ckpt_lib
from mjx_curriculum import fitness as fitness_lib
from mjx_curriculum import polish as polish_lib
from mjx_curriculum import retime as retime_lib
from mjx_curriculum import robust as robust_lib
from mjx_curriculum import search as search_lib
from mjx_curriculum import tasks as tasks_lib
from mjx_curriculum.config import ENV_FIELDS, STRATEGIES, CurriculumConfig, EnvAxis, default_population
from mjx_curriculum.results import CurriculumResult, Progress, StageResult, env_steps
from mjx_curriculum.tasks import EnvParams, Task

__all__ = [
    "STRATEGIES",
    "CurriculumConfig",
    "CurriculumResult",
    "EnvAxis",
    "Progress",
    "StageResult",
    "default_population",
    "request_stop",
    "run_baseline",
    "run_curriculum",
    "stopped_result",
]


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
    prepared: tuple[fitness_lib.Fitness, search_lib.Search] | None = None,
) -> CurriculumResult:
    t0 = time.perf_counter()
    fitness, search = prepared or _prepare(task, config, run, generations, mesh)
    chunk = config.chunk(generations)
    start_knots = _initial_knots(initial_knots, search.knot_shape)
    config_dict = _config_dict(task, config, run, None if initial_knots is None else start_knots)
    checkpointer = None
    if checkpoint_dir is not None:
        # The check only measures: a resumed run may add or change it. Options added since, when
        # off, leave the fingerprint as it was before they existed: older run folders still resume.
        searched = {
            k: v
            for k, v in config_dict.items()
            if k != "check"
            and not (k == "retime" and v == 0)
            and not (k == "restart_from" and v == "best")
            and not (k == "restart_tol" and v == 0)
            and not (k == "retime_failed" and not v)
            and not (k == "split_failed" and v == 0)
            and not (k == "split_min_step" and v == 0)
            and not (k == "polish_failed" and v is None)
            and not (k == "replay_gate" and not v)
            # The search sees the replay's cap only through the gate.
            and not (k == "replay_iterations" and (v is None or not config_dict.get("replay_gate")))
            # Acts only where the run would end: a finished run may be resumed with more.
            and k != "backtrack"
        }
        searched["fitness_options"] = {
            k: v
            for k, v in searched["fitness_options"].items()
            if not (k in ("speed_penalty", "contact_penalty", "end_box_penalty") and v == 0)
            and not (k == "mjx_impl" and v == "jax")
            and not (k == "native_iterations" and v is None)  # as folders written before it
            and k != "warp_chunk"  # speed only: the same states for any value
        }
        checkpointer = ckpt_lib.Checkpointer(Path(checkpoint_dir), ckpt_lib.fingerprint(searched))
    checker = None
    if config.check is not None:
        checker = _check_for(
            task,
            config.num_points,
            fitness.backend,
            config.fitness_options,
            config.check,
            config.replay_iterations,
        )

    root = jax.random.PRNGKey(config.seed)

    def fresh_carry(stage: int, mean: jax.Array, previous: Any, mean_utility: float) -> dict:
        # The warm start itself is the stage's first candidate, so a stage never ends worse than it began.
        key = jax.random.fold_in(root, stage)
        key, k_init = jax.random.split(key)
        carry = {
            "key": key,
            "es": search.start(
                k_init, mean, search.covariance_of(previous), jnp.asarray(previous is not None)
            ),
            "best_x": jnp.asarray(mean, jnp.float32),
            "best_utility": jnp.asarray(mean_utility, jnp.float32),
            "stall": jnp.int32(0),  # generations since the best last improved
            "restarts": jnp.int32(0),
        }
        # Only when used: older checkpoints keep their carry's shape.
        if config.restart_from == "start":
            carry["start_x"] = jnp.asarray(mean, jnp.float32)
        if search_lib.tracks_progress(config):
            carry["patience_ref"] = jnp.asarray(mean_utility, jnp.float32)
        return carry

    def utility_of(flat: jax.Array, env: EnvParams) -> float:
        return float(search.evaluate(jnp.reshape(flat, (1, *search.knot_shape)), env).utility[0])

    def judged(knots: Any, env: EnvParams) -> Any:
        """``search.judge``: metrics that decide success, its refusals counted in the stage's
        ``replay_refusals`` (``config.replay_gate``)."""
        before = search.replay_refusals
        m = search.judge(jnp.asarray(knots, jnp.float32), env)
        progress_state["replay_refusals"] += search.replay_refusals - before
        return m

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

    def retimed_failure(
        knots: np.ndarray, m: Any, env: EnvParams, stage: int
    ) -> tuple[np.ndarray, Any, dict | None]:
        """A failed best's retimings (``config.retime_failed``): the knots, their metrics, what was done."""
        shifted, shifts = retime_lib.candidates(knots, config.retime)
        if all(np.array_equal(c, knots) for c in shifted):
            return knots, m, None
        t0 = time.perf_counter()
        batch = np.concatenate([knots[None], shifted])
        # The stage's test is the nominal episode; the chosen member's metrics from this one call are
        # the stage's one evaluation. With perturbed episodes the ranking is the search's objective.
        mb = judged(batch, env)
        scores, success = np.asarray(mb.utility), np.asarray(mb.success)
        progress_state["nominal_rollouts"] += len(batch)
        if search.robust:
            scores = objective_batch(batch, env, stage)
            progress_state["retime_rollouts"] += len(batch)
        scores = np.where(np.isnan(scores), -np.inf, scores)
        choice = _retiming_choice(scores, success)
        if choice:
            chosen = jax.tree.map(lambda x: np.asarray(x)[choice : choice + 1], mb)  # no device op
        info = {
            "candidates": len(shifted),
            "utility_before": float(scores[0]),
            "utility_after": float(scores[choice]),
            "shift": None if choice == 0 else shifts[choice - 1].to_dict(),
            "success": bool(chosen.success[0]) if choice else False,
            "time_s": time.perf_counter() - t0,  # within the stage's wall_time_s
        }
        return (batch[choice], chosen, info) if choice else (knots, m, info)

    def rescored(carry: dict, utility: float) -> dict:
        """``carry`` with its best's utility lowered to ``utility``, the look's evaluation of the
        same knots, where that is lower (module docstring); counted in the stage's ``rescores``."""
        if search.robust:
            return carry
        recorded = float(carry["best_utility"])
        utility = utility if np.isfinite(utility) else float(np.finfo(np.float32).min)
        if not utility < recorded - _RESCORE_TOL:
            return carry
        progress_state["rescores"] += 1
        # Strongly typed and uncommitted, as the chunk left it: the next chunk reuses its program.
        score = jnp.asarray(np.float32(utility))
        new = {**carry, "best_utility": score}
        if "patience_ref" in carry and float(carry["patience_ref"]) == recorded:
            # The attempt's best is that same outlier: its progress is measured from the new score.
            new["patience_ref"] = score
        return new

    polish_parts: list = []  # the polishes' fitness and search, made at the first polish

    def start_of(solved: StageResult) -> np.ndarray:
        """Where a step after the solved stage starts: its best, or its polished best."""
        polished = [p for p in progress_state["polishes"] if p["stage"] == solved.index and p["used"]]
        return np.asarray(polished[-1]["knots"], np.float32) if polished else solved.best_knots

    def polish(entry: dict) -> np.ndarray:
        """Run the polish ``entry`` names (``config.polish_failed``), record it, return the knots
        that the failed step's retry starts from."""
        solved = next(s for s in stage_results if s.index == entry["stage"])
        k = len(progress_state["polishes"])
        folder = None if checkpoint_dir is None else polish_lib.checkpoint_folder(checkpoint_dir, k)
        polish_config = polish_lib.polish_run_config(config, config.polish_failed)
        if not polish_parts:  # one fitness and search for all of the run's polishes: one compile
            polish_parts.extend(_prepare(task, polish_config, "polish", polish_config.generations, mesh))
        outer = host.progress, host.solved  # the polish reports as its own run
        reported = progress
        if progress is not None:  # its one stage is reported as the stage it polishes

            def reported(p: Progress) -> None:
                progress(p._replace(stage=solved.index))

        try:
            r = _run(
                task,
                polish_config,
                "polish",
                [EnvParams(**solved.env)],
                polish_config.generations,
                False,
                folder,
                reported,
                mesh,
                solved.best_knots,
                tuple(polish_parts),
            )
        finally:
            host.progress, host.solved = outer
        p = r.stages[-1]
        # The gate keeps the polish's best a success on the solved box; if its one nominal
        # evaluation disagrees (a chaotic jump on a GPU), the retry starts from the unpolished best.
        used = bool(p.success)
        progress_state["polishes"].append(
            {
                "stage": solved.index,
                "failed_stage": entry["failed_stage"],
                "env": dict(solved.env),
                "generations": p.generations,
                "utility_before": solved.best_utility,
                "utility_after": p.best_utility,
                "success": p.success,
                "robust_utility": p.robust_utility,
                "success_rate": p.success_rate,
                "changed": not np.array_equal(p.best_knots, solved.best_knots),
                "used": used,
                "population": r.population,
                "env_steps": r.env_steps,
                "wall_time_s": r.wall_time,
                "compile_time_s": r.compile_time,
                "knots": np.asarray(p.best_knots).tolist(),
            }
        )
        progress_state["polishing"] = None
        return p.best_knots if used else solved.best_knots

    def begin(next_stage: int, knots: np.ndarray) -> dict:
        """The carry of the schedule's stage ``next_stage``, started from ``knots``; the progress
        record moved on to it. A redo (``config.backtrack``) starts from ``knots``, the redone
        stage's own start, as they are, and its best so far is none: its result is a sampled member."""
        entry = progress_state["schedule"][next_stage]
        next_env = EnvParams(**entry["env"])
        task.check_env(next_env)
        redo = entry.get("redo_of") is not None
        if redo:
            warm_knots, progress_state["retime"] = np.asarray(knots, np.float32), None
        else:
            warm_knots, progress_state["retime"] = retimed(knots, next_env, next_stage)
        warm = jnp.asarray(warm_knots.reshape(-1))
        # Utility of the warm start in the new environment: the paper's "drop".
        progress_state["initial_utility"] = utility_of(warm, next_env)
        progress_state["initial_knots"] = warm_knots.reshape(-1).tolist()
        start_score = -np.inf if redo else objective_of(warm, next_env, next_stage)
        new = fresh_carry(next_stage, warm, carry["es"], start_score)
        progress_state.update(
            stage=next_stage,
            generation=0,
            best=[],
            mean=[],
            sigma=[],
            stage_elapsed=0.0,
            rescores=0,
            replay_refusals=0,
        )
        return new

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
        "nominal_rollouts": 0,  # single-episode rollouts beyond the generations (retime_failed)
        # The stages to run, in order: each an environment and the configured stage it attempts
        # (None: inserted by a split). Splits insert into it; the checkpoint keeps it.
        "schedule": [{"env": _env_dict(e), "planned": i} for i, e in enumerate(envs)],
        "splits": 0,
        # Polishes of solved stages (config.polish_failed), each with its knots; the one in flight.
        "polishes": [],
        "polishing": None,
        "backtracks": 0,  # spent (config.backtrack)
        "rescores": 0,  # the stage in flight's (module docstring)
        "replay_refusals": 0,  # the stage in flight's (config.replay_gate)
    }
    start = jnp.asarray(start_knots.reshape(-1))
    carry = fresh_carry(0, start, None, -np.inf)
    restored = checkpointer.restore(carry) if checkpointer is not None else None
    if restored is not None:
        carry, progress_state = restored
        progress_state.setdefault("retime", None)
        progress_state.setdefault("retime_rollouts", 0)
        progress_state.setdefault("nominal_rollouts", 0)
        progress_state.setdefault(
            "schedule", [{"env": _env_dict(e), "planned": i} for i, e in enumerate(envs)]
        )
        progress_state.setdefault("splits", 0)
        progress_state.setdefault("polishes", [])
        progress_state.setdefault("polishing", None)
        progress_state.setdefault("backtracks", 0)
        progress_state.setdefault("rescores", 0)
        progress_state.setdefault("replay_refusals", 0)
    else:
        with search_lib.CompileTimer() as start_timer:  # the start's evaluations compile too (on MJX)
            start_knots, progress_state["retime"] = retimed(start_knots, envs[0], 0)
            start = jnp.asarray(start_knots.reshape(-1))
            progress_state["initial_utility"] = utility_of(start, envs[0])
            progress_state["initial_knots"] = start_knots.reshape(-1).tolist()
            carry = fresh_carry(0, start, None, objective_of(start, envs[0], 0))
        progress_state["compile_time"] += start_timer.seconds
    stage_results = [StageResult.from_json(s) for s in progress_state["stages"]]
    if progress_state["done"] and stop_on_failure and stage_results and not stage_results[-1].success:
        # A run that ended on a failure, resumed with backtracks to spend (config.backtrack): it goes on.
        failed = progress_state["stage"]
        redo = _backtrack(config, stage_results, progress_state["schedule"], failed, progress_state)
        if redo is not None:
            progress_state["done"] = False
            carry = begin(failed + 1, redo)

    host = search_lib.host
    host.progress = progress
    host.solved = sum(s.success for s in stage_results)
    with search_lib.CompileTimer() as timer:
        try:
            while not progress_state["done"]:
                if host.interrupted:  # asked before this run started: nothing new to save
                    _stop()
                if progress_state["polishing"] is not None:  # stopped inside a polish: on with it
                    carry = begin(progress_state["stage"] + 1, polish(progress_state["polishing"]))
                    if checkpointer is not None:
                        _save(checkpointer, carry, progress_state, timer, t0)
                    continue
                stage = progress_state["stage"]
                schedule = progress_state["schedule"]
                env = EnvParams(**schedule[stage]["env"])
                # A resumed stage keeps the time it ran before the interruption (to its last save).
                stage_t0 = time.perf_counter() - progress_state.get("stage_elapsed", 0.0)
                m = None  # the evaluation of the best knots that decides the stage, once made
                redo_of = schedule[stage].get("redo_of")
                if config.stop_when_solved and progress_state["generation"] == 0 and redo_of is None:
                    # A warm start from an easier stage often solves this one already: a look before
                    # the first generation ends such a stage with none run.
                    m = judged(jnp.reshape(carry["best_x"], (1, *search.knot_shape)), env)
                while progress_state["generation"] < generations and (m is None or not bool(m.success[0])):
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
                        m = judged(jnp.reshape(carry["best_x"], (1, *search.knot_shape)), env)
                        if bool(m.success[0]):
                            break
                        carry = rescored(carry, float(m.utility[0]))
                    if checkpointer is not None and progress_state["generation"] < generations:
                        _save(checkpointer, carry, progress_state, timer, t0, stage_t0)
                    if host.interrupted and progress_state["generation"] < generations:
                        _stop()  # after the save: the chunk's work is kept
                best_knots = np.asarray(carry["best_x"]).reshape(search.knot_shape)
                if m is None or not bool(m.success[0]):
                    # One evaluation per stage result: repeated rollouts of a chaotic jump on a GPU
                    # can differ (docs/RESULTS.md), so a second look could contradict the first.
                    m = judged(best_knots[None], env)
                final_retime = None
                if config.retime_failed and config.retime > 0 and not bool(m.success[0]):
                    best_knots, m, final_retime = retimed_failure(best_knots, m, env, stage)
                refinement = None
                if search.refiner is not None:
                    before = search.replay_refusals
                    best_knots, m, refinement = search_lib.refine_stage(search, best_knots, m, env)
                    progress_state["replay_refusals"] += search.replay_refusals - before
                result = StageResult(
                    index=stage,
                    env=_env_dict(env),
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
                    rescores=progress_state["rescores"],
                    replay_refusals=progress_state["replay_refusals"],
                    refinement=refinement,
                    wall_time=time.perf_counter()
                    - stage_t0
                    + (progress_state["retime"] or {}).get("time_s", 0.0),
                    final_retime=final_retime,
                    # After the stage's clock: the check is not part of its time to solve.
                    check=None if checker is None else checker(best_knots, env, stage),
                    retime=progress_state["retime"],
                    planned=schedule[stage]["planned"],
                    redo_of=redo_of,
                    **search_lib.episode_summary(search, best_knots, env, config.seed, stage),
                )
                stage_results.append(result)
                host.solved += int(result.success)
                progress_state["stages"].append(result.to_json())
                split = None
                # A failed redo is neither polished nor split (the last solved box may be taller than
                # its own): it backtracks again, while backtracks last.
                to_polish = (
                    None
                    if result.success or redo_of is not None
                    else _polish_target(config, stage_results, progress_state)
                )
                if to_polish is not None:
                    # The solved stage's best polished, then the failed step again from it. Saved
                    # first: a stop inside the polish resumes there, not at this stage's end.
                    schedule.insert(stage + 1, dict(schedule[stage]))
                    progress_state["polishing"] = {"stage": to_polish.index, "failed_stage": stage}
                    if checkpointer is not None:
                        _save(checkpointer, carry, progress_state, timer, t0)
                    best_knots = polish(progress_state["polishing"])
                elif (
                    not result.success and redo_of is None and progress_state["splits"] < config.split_failed
                ):
                    split = _split(stage_results, schedule[stage], config.split_min_step)
                if split is not None:
                    # The midpoint, from the last solved stage's (polished) best, then the failed one again.
                    last_solved, midpoint = split
                    retry = dict(schedule[stage])
                    schedule[stage + 1 : stage + 1] = [{"env": midpoint, "planned": None}, retry]
                    progress_state["splits"] += 1
                    best_knots = start_of(last_solved)
                redo = None
                if split is None and to_polish is None and stop_on_failure and not result.success:
                    redo = _backtrack(config, stage_results, schedule, stage, progress_state)
                if redo is not None:
                    best_knots = redo
                if (
                    split is None
                    and to_polish is None
                    and redo is None
                    and (stage == len(schedule) - 1 or (stop_on_failure and not result.success))
                ):
                    progress_state["done"] = True
                else:
                    carry = begin(stage + 1, best_knots)
                if checkpointer is not None:
                    _save(checkpointer, carry, progress_state, timer, t0)
                if host.interrupted and not progress_state["done"]:
                    _stop()
        except jax.errors.JaxRuntimeError as e:
            # Ctrl-C inside a host callback (the native rollout, say) reaches here wrapped by XLA.
            # A terminal's Ctrl-C also reaches the compiler's own processes (ptxas, on a GPU): one
            # killed while a stop is pending fails that compile. Either way the stop was asked for,
            # and the last checkpoint stands.
            if "KeyboardInterrupt" in str(e) or host.interrupted:
                host.interrupted = False  # the request is answered
                raise KeyboardInterrupt from e
            raise
        finally:
            host.progress = None
            if checkpointer is not None:
                checkpointer.close()
    failed = CurriculumResult.first_unrecovered_failure(stage_results)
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
        env_steps=env_steps(
            progress_state,
            sum(s.generations for s in stage_results),
            search.population,
            robust_lib.rollouts_per_member(fitness.options),
            task.num_steps * task.n_substeps,
        ),
        polishes=list(progress_state["polishes"]),
    )


def _prepare(
    task: Task, config: CurriculumConfig, run: str, generations: int, mesh: Any
) -> tuple[fitness_lib.Fitness, search_lib.Search]:
    """A run's fitness and its compiled search (compiled at first use)."""
    fitness = fitness_lib.make_fitness(
        task, config.num_points, config.backend, options=config.fitness_options, mesh=mesh
    )
    return fitness, search_lib.Search(task, config, fitness, run, generations)


# The curriculum and its baseline share one check (and so its compiled programs: on a GPU an MJX
# compile costs 15 to 45 s). Every argument is hashable: the task by identity, the configs by value.
_check_for = functools.lru_cache(maxsize=8)(check_lib.make_check)


# A look's score this far below the recorded one replaces it (float32 rounding of one MJX rollout
# against another is far smaller; the outliers it is for differ by tens to hundreds).
_RESCORE_TOL = 1e-3


def _config_dict(task: Task, config: CurriculumConfig, run: str, start_knots: Any) -> dict[str, Any]:
    d = dict(config.to_dict(), run=run, task=task.name)
    if math.isfinite(task.max_body_contact):  # part of the success test, which ends stages early
        d["max_body_contact"] = task.max_body_contact
    if task.end_off_box:  # part of the success test too
        d["end_off_box"] = True
    if start_knots is not None:  # part of the fingerprint: a resume must start from the same knots
        d["initial_knots"] = np.asarray(start_knots).tolist()
    return d


def _env_dict(env: EnvParams) -> dict[str, float]:
    return {k: float(getattr(env, k)) for k in ENV_FIELDS}


def _split(
    stages: list[StageResult], failed: dict, min_step: float = 0.0
) -> tuple[StageResult, dict[str, float]] | None:
    """Where a split of the failed ``failed`` schedule entry goes: the last solved stage and the
    environment halfway from it to the failed one; None without a solved stage or room between them
    (a gap below a millimetre in every field, or a half-step below ``min_step`` in every field)."""
    solved = next((s for s in reversed(stages) if s.success), None)
    if solved is None:
        return None
    a, b = solved.env, failed["env"]
    midpoint = {k: 0.5 * (a[k] + b[k]) for k in b}
    # Below a millimetre (or a part in 10^3 of a scale) the midpoint is the same task again.
    if all(abs(b[k] - a[k]) < 1e-3 for k in b):
        return None
    if all(0.5 * abs(b[k] - a[k]) < min_step - 1e-9 for k in b):  # 1e-9: 0.3 - 0.275 is not 0.025
        return None
    return solved, midpoint


def _backtrack(
    config: CurriculumConfig, stages: list[StageResult], schedule: list[dict], failed: int, progress: dict
) -> np.ndarray | None:
    """After the failed stage ``failed`` that nothing else recovers: a backtrack
    (``config.backtrack``) inserted into ``schedule`` and counted, and the knots the redo starts
    from; None when the run's backtracks are spent or no stage was solved.

    The redone stage is the last one whose jump a search found: a stage solved by its start alone
    (no generation) moved on the jump before it, so the backtrack goes behind it. Its box is redone
    from that stage's start, the boxes solved since are solved again from the new jump, then the
    failed box is retried. A redo that fails goes one jump further back: the stage whose jump the
    redone stage started from (again past stages solved by their start) is redone, then the boxes
    on the way to the failed redo's; what followed that redo is already next in the schedule. With
    no jump further back, the failed redo is redone from its own start.
    """
    if progress["backtracks"] >= config.backtrack:
        return None
    entry = schedule[failed]
    if entry.get("redo_of") is not None:
        back = _searched_ancestor(stages, _started_from(stages, entry["redo_of"]))
        if back is None:
            inserted = [dict(entry)]
        else:
            inserted = [_redo_entry(stages[back])]
            lineage, at = [], entry["redo_of"]
            while at is not None and at != back:  # the boxes from the redone jump up to the failed redo's
                lineage.insert(0, stages[at])
                at = _started_from(stages, at)
            inserted += _entries(lineage, exclude=[inserted[0]["env"]])
    else:
        solved = [s for s in stages if s.success]
        if not solved:
            return None
        searched = [s for s in solved if s.generations > 0 or s.redo_of is not None]
        redone = searched[-1] if searched else solved[-1]
        inserted = [_redo_entry(redone)]
        since = [s for s in solved if s.index > redone.index]
        inserted += _entries(since, exclude=[inserted[0]["env"], entry["env"]])
        inserted.append(dict(entry))
    schedule[failed + 1 : failed + 1] = inserted
    progress["backtracks"] += 1
    return np.asarray(stages[inserted[0]["redo_of"]].initial_knots, np.float32)


def _redo_entry(stage: StageResult) -> dict:
    """The schedule entry that redoes ``stage``'s box from its start; a redo of a redo starts where
    the first one did: the original stage's start."""
    origin = stage.redo_of if stage.redo_of is not None else stage.index
    return {"env": dict(stage.env), "planned": stage.planned, "redo_of": origin}


def _entries(stages: list[StageResult], exclude: list[dict]) -> list[dict]:
    """Schedule entries for the boxes of ``stages``, in order, each once, none of ``exclude``'s."""
    entries: list[dict] = []
    for s in stages:
        if s.env not in exclude and s.env not in [e["env"] for e in entries]:
            entries.append({"env": dict(s.env), "planned": s.planned})
    return entries


def _started_from(stages: list[StageResult], index: int) -> int | None:
    """The stage whose best (or polished best) stage ``index`` of a run that stops on failure
    started from; None for the first stage. The rules of the driver: after a solved stage its best;
    after a failed one (a split's midpoint or retry, a polish's retry) the last solved stage's; a
    redo started where the stage it redoes did."""
    s = stages[index]
    if s.redo_of is not None:
        return _started_from(stages, s.redo_of)
    if index == 0:
        return None
    if stages[index - 1].success:
        return index - 1
    return next((t.index for t in reversed(stages[:index]) if t.success), None)


def _searched_ancestor(stages: list[StageResult], index: int | None) -> int | None:
    """``index``, or the first stage back along its line of starts whose jump a search found (a
    redo, or a stage that ran generations): a stage solved by its start carried the jump before it."""
    while index is not None and stages[index].generations == 0 and stages[index].redo_of is None:
        index = _started_from(stages, index)
    return index


def _polish_target(config: CurriculumConfig, stages: list[StageResult], progress: dict) -> StageResult | None:
    """The solved stage to polish after a failed one (``config.polish_failed``): the last solved
    stage, unless it was polished already or the run's polishes are spent; else None."""
    if config.polish_failed is None or len(progress["polishes"]) >= config.polish_failed.limit:
        return None
    solved = next((s for s in reversed(stages) if s.success), None)
    if solved is None or any(p["stage"] == solved.index for p in progress["polishes"]):
        return None
    return solved


def _retiming_choice(scores: np.ndarray, success: np.ndarray) -> int:
    """Which of a failed best (index 0) and its retimings (1..) to keep: the succeeding retiming with
    the highest score, else the highest-scoring retiming if it beats the best, else the best."""
    pool = np.flatnonzero(success[1:]) + 1
    if pool.size:
        return int(pool[np.argmax(scores[pool])])
    choice = 1 + int(np.argmax(scores[1:]))
    return choice if scores[choice] > scores[0] else 0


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


def request_stop(requested: bool = True) -> None:
    """Ask the running search to stop at its next checkpoint (or withdraw the request).

    Safe to call from a signal handler or the progress callback: it only sets a flag.
    :func:`run_curriculum` and :func:`run_baseline` look at it after each chunk of
    ``checkpoint_every`` generations (after saving the chunk) and at each stage's end;
    there they raise ``KeyboardInterrupt`` and clear the request. A request made
    between runs stops the next run before its first chunk. Stopping this way, rather
    than by an exception raised mid-chunk, never breaks off XLA inside a host
    callback, so the chunk's work is saved and the process exits cleanly.

    Args:
      requested: ``False`` withdraws a pending request.
    """
    search_lib.host.interrupted = bool(requested)


def _stop() -> None:
    search_lib.host.interrupted = False  # the request is answered
    raise KeyboardInterrupt


def _save(checkpointer, carry, progress_state, timer, t0, stage_t0: float | None = None) -> None:
    state = dict(progress_state)
    state["wall_time"] = progress_state["wall_time"] + time.perf_counter() - t0
    if stage_t0 is not None:  # inside a stage: what it has run so far, for a resumed stage's wall time
        state["stage_elapsed"] = time.perf_counter() - stage_t0
    state["compile_time"] = progress_state["compile_time"] + timer.seconds
    # The stage's restarts so far, for --status (the carry holds them; reading it needs its template).
    state["restarts"] = int(carry["restarts"])
    checkpointer.save(_step_of(progress_state), carry, state)


def _step_of(progress_state) -> int:
    return (
        int(progress_state["stage"]) * 1_000_000
        + int(progress_state["generation"])
        + len(progress_state["stages"])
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


def stopped_result(
    task: Task | str,
    config: CurriculumConfig,
    checkpoint_dir: str | Path,
    run: str = "curriculum",
    *,
    initial_knots: Any = None,
) -> CurriculumResult | None:
    """What the latest checkpoint in ``checkpoint_dir`` holds of a run, stopped or not, as a result.

    For the outputs of a run that a stop (:func:`request_stop`, Ctrl-C) ended early: its finished
    stages, and in ``stopped`` the stage in flight (:meth:`CurriculumResult.from_progress`). Reads
    only. ``None`` where the folder holds no checkpoint. ``stopped["best_knots"]``, ``(N,
    action_dim)``, is the stage in flight's best member so far, read from the checkpoint's carry.

    Args:
      task, config: the run's (a resumed run's saved configuration).
      checkpoint_dir: the run's ``checkpoint_dir``.
      run: ``"curriculum"`` or ``"baseline"``.
      initial_knots: as given to :func:`run_curriculum`.
    """
    if run not in ("curriculum", "baseline"):
        raise ValueError(f"run must be 'curriculum' or 'baseline', got {run!r}")
    task = tasks_lib.get(task) if isinstance(task, str) else task
    found = ckpt_lib.read_checkpoint(checkpoint_dir)
    if found is None:
        return None
    _, progress, carry = found
    planned = len(config.stage_envs(task))
    shape = (config.num_points, task.action_dim)
    start = None if initial_knots is None else _initial_knots(initial_knots, shape)
    result = CurriculumResult.from_progress(
        progress,
        run=run,
        task=task.name,
        backend=fitness_lib.default_backend() if config.backend == "auto" else config.backend,
        population=config.resolved_population(task),
        config=_config_dict(task, config, run, start),
        planned_stages=planned if run == "curriculum" else 1,
        stage_generations=config.generations if run == "curriculum" else config.baseline_generations(task),
        rollout_steps=task.num_steps * task.n_substeps,
        episodes=robust_lib.rollouts_per_member(config.fitness_options),
    )
    if result.stopped is not None and "best_x" in carry and "polishing" not in result.stopped:
        # The stage in flight's best member so far (its start until a generation beats it).
        best = np.asarray(carry["best_x"], np.float32).reshape(shape)
        result.stopped["best_knots"] = best
    return result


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
        config.baseline_generations(task),
        False,
        checkpoint_dir,
        progress,
        mesh,
    )
