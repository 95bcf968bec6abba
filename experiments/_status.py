"""``--status``: what a run folder's checkpoints say about a run in flight or stopped.

Reads only (the run may still be writing the folder) and runs nothing: for the
curriculum and the baseline, the stages finished, the stage in flight, its
generation, its best utility so far, its restarts, the time spent and, at the
run's pace so far, how long the stage's remaining budget takes at most.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

__all__ = ["status_lines"]


def _height(env: dict) -> str:
    return f"{env['box_height']:.4g} m"


def _best(values, initial) -> float:
    finite = [v for v in [initial, *values] if v is not None and math.isfinite(v)]
    return max(finite) if finite else float("nan")


def _run_lines(name: str, progress: dict, generations: int, polish: dict | None = None) -> list[str]:
    """Lines for one run's progress record (``Checkpointer.save``'s ``progress``); ``polish``: the
    progress record of the polish in flight (``CurriculumConfig.polish_failed``), if it has saved one."""
    schedule, finished = progress["schedule"], progress["stages"]
    spent = (
        f"{progress['wall_time']:.0f} s run by its last checkpoint (compile {progress['compile_time']:.0f} s)"
    )
    lines = []
    if len(schedule) > 1 or finished:
        solved = sum(bool(s["success"]) for s in finished)
        lines.append(
            f"{name}: {len(finished)} of {len(schedule)} planned stages finished, {solved} solved; {spent}"
        )
        for s in finished:
            outcome = "solved" if s["success"] else "failed"
            lines.append(
                f"  stage {s['index']} box {_height(s['env'])}{_redo(s)}: {outcome} after {s['generations']} "
                f"generations, best {s['best_utility']:.3f}, goal {s['goal_distance']:.3f} m"
            )
    else:
        lines.append(f"{name}: {spent}")
    for p in progress.get("polishes", []):
        lines.append(
            f"  stage {p['stage']}'s best polished after stage {p['failed_stage']} failed: J "
            f"{p['utility_before']:.3f} -> {p['utility_after']:.3f}"
        )
    if progress["done"]:
        lines.append(f"  {name} finished")
        return lines
    polishing = progress.get("polishing")
    if polishing is not None:
        solved = next(s for s in finished if s["index"] == polishing["stage"])
        gen = "not started" if polish is None else f"generation {int(polish['generation'])}"
        lines.append(
            f"  now polishing stage {polishing['stage']}'s best (box {_height(solved['env'])}): {gen}; "
            f"then stage {int(progress['stage']) + 1} tries box {_height(schedule[int(progress['stage']) + 1]['env'])} again"
        )
        return lines
    stage = int(progress["stage"])
    env = schedule[stage]["env"] if stage < len(schedule) else None
    where = f"stage {stage}" + (f" box {_height(env)}{_redo(schedule[stage])}" if env is not None else "")
    gen = int(progress["generation"])
    # A redo's start is not one of its candidates (CurriculumConfig.backtrack).
    redo = env is not None and schedule[stage].get("redo_of") is not None
    best = _best(progress["best"], None if redo else progress["initial_utility"])
    restarts = progress.get("restarts")  # absent from checkpoints written before it was recorded
    lines.append(
        f"  now {where}: generation {gen} of {generations}, best so far {best:.3f} "
        f"(start {progress['initial_utility']:.3f})" + ("" if restarts is None else f", {restarts} restarts")
    )
    run_gens = sum(int(s["generations"]) for s in finished) + gen
    left = generations - gen
    if run_gens > 0 and left > 0:
        # The run's own pace so far (compile excluded); a stage that ends once solved may end sooner.
        pace = max(progress["wall_time"] - progress["compile_time"], 0.0) / run_gens
        lines.append(
            f"  at {pace:.3g} s a generation so far, the stage's other {left} generations "
            f"take at most {_duration(pace * left)}"
        )
    return lines


def _redo(entry: dict) -> str:
    """`` (a redo of stage N's box)`` for a stage or schedule entry that a backtrack inserted."""
    return "" if entry.get("redo_of") is None else f" (a redo of stage {entry['redo_of']}'s box)"


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def status_lines(out: Path, stage_generations: int, baseline_generations: int, skip=()) -> list[str]:
    """The status of the run in ``out``.

    Args:
      out: a run folder (``docs/outputs.md``).
      stage_generations: K, a curriculum stage's generation budget.
      baseline_generations: the baseline's whole budget.
      skip: the runs that the run's configuration skips (``"curriculum"``, ``"baseline"``).
    """
    from mjx_curriculum.checkpoint import read_progress
    from mjx_curriculum.polish import checkpoint_folder

    lines = []
    going_on = False  # a run whose checkpoint is not at its end
    for name, generations in (("curriculum", stage_generations), ("baseline", baseline_generations)):
        if name in skip:
            lines.append(f"{name}: skipped")
            continue
        found = read_progress(out / "checkpoints" / name)
        if found is None:
            lines.append(f"{name}: no checkpoint yet")
            continue
        polish = None
        if found[1].get("polishing") is not None:  # the polish in flight keeps its own checkpoints
            k = len(found[1].get("polishes", []))
            inner = read_progress(checkpoint_folder(out / "checkpoints" / name, k))
            polish = None if inner is None else inner[1]
        going_on = going_on or not found[1]["done"]
        lines += _run_lines(name, found[1], generations, polish)
    metrics = out / "metrics.json"
    if metrics.is_file():
        try:
            stopped = json.loads(metrics.read_text()).get("stopped", False)
        except ValueError:  # being written
            stopped = False
        if stopped:
            lines.append("the run was stopped: metrics.json holds what its checkpoints held then")
        elif going_on:  # a finished run resumed with more to do (--backtrack)
            lines.append("metrics.json holds the run's earlier end: it has gone on since")
        else:
            lines.append("the run has ended: metrics.json is written")
    return lines
