"""What a run leaves behind: metrics.json, best_knots.npz, curves.png, a summary table.

The schema of ``metrics.json`` is in ``docs/outputs.md`` and in
:data:`METRICS_SCHEMA` (JSON Schema), which the tests validate against.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from mjx_curriculum.curriculum import CurriculumResult
from mjx_curriculum.fitness import DIVERGED_UTILITY

__all__ = ["METRICS_SCHEMA", "json_safe", "plot_curves", "summary_table", "write_metrics"]

SCHEMA_VERSION = 1

_STAGE = {
    "type": "object",
    "required": [
        "index",
        "env",
        "generations",
        "best_utility",
        "initial_utility",
        "success",
        "final_position",
        "goal_distance",
        "uprightness",
        "max_height",
        "diverged",
        "wall_time_s",
    ],
    "properties": {
        "index": {"type": "integer", "minimum": 0},
        "planned": {"type": ["integer", "null"], "minimum": 0},
        "redo_of": {"type": ["integer", "null"], "minimum": 0},
        "env": {"type": "object", "required": ["box_height", "friction_scale", "force_scale"]},
        "generations": {"type": "integer", "minimum": 0},
        "best_utility": {"type": "number"},
        "initial_utility": {"type": "number"},
        "success": {"type": "boolean"},
        "final_position": {"type": "array", "items": {"type": "number"}},
        "goal_distance": {"type": "number"},
        "uprightness": {"type": "number"},
        "max_height": {"type": "number"},
        "diverged": {"type": "boolean"},
        "wall_time_s": {"type": "number", "minimum": 0},
        "robust_utility": {"type": ["number", "null"]},
        "success_rate": {"type": ["number", "null"], "minimum": 0, "maximum": 1},
        "min_uprightness": {"type": ["number", "null"], "minimum": -1, "maximum": 1},
        "end_speed": {"type": ["number", "null"], "minimum": 0},
        "body_contact_time_s": {"type": ["number", "null"], "minimum": 0},
        "restarts": {"type": "integer", "minimum": 0},
        "rescores": {"type": "integer", "minimum": 0},
        "replay_refusals": {"type": "integer", "minimum": 0},
        "refinement": {
            "type": ["object", "null"],
            "required": [
                "accepted",
                "steps",
                "score_before",
                "score_after",
                "utility_before",
                "utility_after",
                "smoothness_before",
                "smoothness_after",
                "finite",
                "grad_norms",
                "scores",
                "surrogate",
                "time_s",
            ],
            "properties": {
                "accepted": {"type": "boolean"},
                "steps": {"type": "integer", "minimum": 1},
                "finite": {"type": "boolean"},
                "smoothness_before": {"type": ["number", "null"], "minimum": 0},
                "smoothness_after": {"type": ["number", "null"], "minimum": 0},
                "grad_norms": {"type": "array", "items": {"type": ["number", "null"]}},
                "scores": {"type": "array", "items": {"type": ["number", "null"]}},
                "surrogate": {"type": "array", "items": {"type": ["number", "null"]}},
                "time_s": {"type": "number", "minimum": 0},
            },
        },
        "final_retime": {
            "type": ["object", "null"],
            "required": ["candidates", "utility_before", "utility_after", "shift", "success"],
            "properties": {
                "candidates": {"type": "integer", "minimum": 1},
                "utility_before": {"type": ["number", "null"]},
                "utility_after": {"type": ["number", "null"]},
                "success": {"type": "boolean"},
                "time_s": {"type": "number", "minimum": 0},
                "shift": {"type": ["object", "null"]},
            },
        },
        "retime": {
            "type": ["object", "null"],
            "required": ["candidates", "utility_before", "utility_after", "shift"],
            "properties": {
                "candidates": {"type": "integer", "minimum": 1},
                "utility_before": {"type": ["number", "null"]},
                "utility_after": {"type": ["number", "null"]},
                "time_s": {"type": "number", "minimum": 0},
                "shift": {
                    "type": ["object", "null"],
                    "required": ["direction", "index", "length"],
                    "properties": {
                        "direction": {"enum": ["advance", "delay"]},
                        "index": {"type": "integer", "minimum": 1},
                        "length": {"type": "integer", "minimum": 1},
                    },
                },
            },
        },
        "check": {
            "type": ["object", "null"],
            "required": ["replay", "perturbed", "time_s"],
            "properties": {
                "replay": {
                    "type": ["object", "null"],
                    "required": ["success", "utility", "goal_distance", "end_speed", "diverged"],
                    "properties": {
                        "success": {"type": "boolean"},
                        "utility": {"type": ["number", "null"]},
                        "goal_distance": {"type": ["number", "null"], "minimum": 0},
                        "end_speed": {"type": ["number", "null"], "minimum": 0},
                        "body_contact_time_s": {"type": ["number", "null"], "minimum": 0},
                        "diverged": {"type": "boolean"},
                        "touching_box_at_end": {"type": ["array", "null"], "items": {"type": "string"}},
                    },
                },
                "perturbed": {
                    "type": ["object", "null"],
                    "required": [
                        "episodes",
                        "success_rate",
                        "mean_utility",
                        "min_utility",
                        "diverged",
                        "height_noise",
                        "friction_noise",
                        "force_noise",
                        "mass_noise",
                        "seed",
                    ],
                    "properties": {
                        "episodes": {"type": "integer", "minimum": 1},
                        "success_rate": {"type": "number", "minimum": 0, "maximum": 1},
                        "mean_utility": {"type": ["number", "null"]},
                        "min_utility": {"type": ["number", "null"]},
                        "diverged": {"type": "integer", "minimum": 0},
                        "height_noise": {"type": "number", "minimum": 0},
                        "friction_noise": {"type": "number", "minimum": 0},
                        "force_noise": {"type": "number", "minimum": 0},
                        "mass_noise": {"type": "number", "minimum": 0},
                        "seed": {"type": "integer"},
                    },
                },
                "time_s": {"type": "number", "minimum": 0},
            },
        },
    },
}
_POLISH = {
    "type": "object",
    "required": [
        "stage",
        "failed_stage",
        "env",
        "generations",
        "utility_before",
        "utility_after",
        "success",
        "changed",
        "used",
        "population",
        "env_steps",
        "wall_time_s",
        "compile_time_s",
    ],
    "properties": {
        "stage": {"type": "integer", "minimum": 0},
        "failed_stage": {"type": "integer", "minimum": 0},
        "env": {"type": "object", "required": ["box_height", "friction_scale", "force_scale"]},
        "generations": {"type": "integer", "minimum": 1},
        "utility_before": {"type": "number"},
        "utility_after": {"type": "number"},
        "success": {"type": "boolean"},
        "robust_utility": {"type": ["number", "null"]},
        "success_rate": {"type": ["number", "null"], "minimum": 0, "maximum": 1},
        "changed": {"type": "boolean"},
        "used": {"type": "boolean"},
        "population": {"type": "integer", "minimum": 2},
        "env_steps": {"type": "integer", "minimum": 0},
        "wall_time_s": {"type": "number", "minimum": 0},
        "compile_time_s": {"type": "number", "minimum": 0},
    },
}
_RUN = {
    "type": "object",
    "required": [
        "run",
        "task",
        "backend",
        "population",
        "planned_stages",
        "completed_stages",
        "failed_stage",
        "solved",
        "wall_time_s",
        "compile_time_s",
        "env_steps",
        "stages",
    ],
    "properties": {
        "run": {"enum": ["curriculum", "baseline"]},
        "task": {"type": "string"},
        "backend": {"enum": ["mjx", "native"]},
        "population": {"type": "integer", "minimum": 2},
        "planned_stages": {"type": "integer", "minimum": 1},
        "completed_stages": {"type": "integer", "minimum": 0},
        "failed_stage": {"type": ["integer", "null"]},
        "solved": {"type": "boolean"},
        "wall_time_s": {"type": "number", "minimum": 0},
        "compile_time_s": {"type": "number", "minimum": 0},
        "env_steps": {"type": "integer", "minimum": 0},
        "stages": {"type": "array", "items": _STAGE},
        # Absent from files written before polishes existed (CurriculumConfig.polish_failed).
        "polishes": {"type": "array", "items": _POLISH},
        # Absent from files written before stopped runs wrote metrics.json.
        "stopped": {
            "oneOf": [
                {"type": "null"},
                {
                    "type": "object",
                    "required": ["stage", "env", "generation", "generations", "best_utility"],
                    "properties": {
                        "stage": {"type": "integer", "minimum": 0},
                        "env": {"type": "object"},
                        "planned": {"type": ["integer", "null"]},
                        "redo_of": {"type": ["integer", "null"]},
                        "generation": {"type": "integer", "minimum": 0},
                        "generations": {"type": "integer", "minimum": 1},
                        "best_utility": {"type": ["number", "null"]},
                        "initial_utility": {"type": ["number", "null"]},
                        "restarts": {"type": "integer", "minimum": 0},
                        "polishing": {
                            "type": "object",
                            "required": ["stage", "failed_stage"],
                            "properties": {
                                "stage": {"type": "integer", "minimum": 0},
                                "failed_stage": {"type": "integer", "minimum": 0},
                            },
                        },
                    },
                },
            ]
        },
    },
}
METRICS_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "type": "object",
    "required": ["schema_version", "task", "device", "curriculum", "baseline"],
    "properties": {
        "schema_version": {"const": SCHEMA_VERSION},
        "task": {"type": "string"},
        "device": {"type": "string"},
        "curriculum": {"oneOf": [_RUN, {"type": "null"}]},
        "baseline": {"oneOf": [_RUN, {"type": "null"}]},
        "stopped": {"type": "boolean"},  # absent from files written before stopped runs wrote one
    },
}


def json_safe(obj):
    """``obj`` with every non-finite float replaced by None (JSON has no inf or nan: they become null)."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [json_safe(v) for v in obj]
    return obj


def write_metrics(
    folder: Path,
    task: str,
    device: str,
    curriculum: CurriculumResult | None,
    baseline: CurriculumResult | None,
    stopped: bool = False,
) -> Path:
    """``metrics.json`` and ``best_knots.npz`` in ``folder``.

    ``stopped``: a stop ended the run before its end; the results are what its checkpoints held
    (:func:`mjx_curriculum.stopped_result`), and a run that had not started is ``None``.
    """
    data = {
        "schema_version": SCHEMA_VERSION,
        "task": task,
        "device": device,
        "stopped": bool(stopped),
        "curriculum": curriculum.summary() if curriculum else None,
        "baseline": baseline.summary() if baseline else None,
    }
    path = folder / "metrics.json"
    path.write_text(json.dumps(json_safe(data), indent=2))
    arrays = {}
    for name, result in (("curriculum", curriculum), ("baseline", baseline)):
        if result is not None:
            arrays.update({f"{name}_{k}": v for k, v in result.arrays().items()})
    np.savez(folder / "best_knots.npz", **arrays)
    return path


def _is_number(x) -> bool:
    return x is not None and bool(np.isfinite(x))


def _plottable(values: np.ndarray) -> np.ndarray:
    # A generation whose every member diverged scores DIVERGED_UTILITY (-1e10): a gap, not a cliff
    # that would flatten every other curve onto the axis.
    values = np.asarray(values, np.float64)
    return np.where(values <= DIVERGED_UTILITY / 2, np.nan, values)


def _best_so_far(initial: float, per_generation: np.ndarray) -> np.ndarray:
    # What the stage keeps after each generation: its start or any generation's best. A restart
    # from the stage's start draws a dip in the per-generation best, not in this.
    values = _plottable(np.concatenate([[initial], np.asarray(per_generation, np.float64)]))
    return np.fmax.accumulate(values)[1:]


class _InFlight(NamedTuple):
    """What ``plot_curves`` draws of a stopped run's stage in flight (``success`` None: undecided)."""

    env: dict
    best_per_generation: np.ndarray
    initial_utility: float
    success: None = None


def _drawn_stages(result: CurriculumResult) -> list:
    """The run's stages, then its stage in flight when a stop ended it."""
    st = result.stopped
    if st is None:
        return list(result.stages)
    initial = st["initial_utility"]
    flight = _InFlight(
        st["env"],
        np.asarray(st["best_per_generation"], np.float64),
        -np.inf if initial is None else float(initial),
    )
    return [*result.stages, flight]


def plot_curves(
    path: Path, curriculum: CurriculumResult | None, baseline: CurriculumResult | None, title: str = ""
) -> Path:
    """The paper's Fig. 3: best utility per generation over all stages; the baseline dashed.

    Each run draws two lines: each generation's best member (thin), and the best found so far in
    its stage, counting the stage's start (thick): restarts make the first dip, not the second.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    at_start = False  # a stage solved by its start (no generation) was drawn
    title_pad = 6.0  # points between the axes and the title
    if curriculum is not None:
        start = 0
        refined = False
        total = max(1, sum(len(st.best_per_generation) for st in _drawn_stages(curriculum)))
        if baseline is not None:
            total = max(total, len(_drawn_stages(baseline)[0].best_per_generation))
        for s in _drawn_stages(curriculum):
            gens = np.arange(start, start + len(s.best_per_generation)) + 1
            color = "tab:gray" if s.success is None else ("tab:blue" if s.success else "tab:red")
            ax.plot(gens, _plottable(s.best_per_generation), "-", color=color, lw=0.7, alpha=0.45)
            ax.plot(gens, _best_so_far(s.initial_utility, s.best_per_generation), "-", color=color, lw=1.8)
            if not len(gens) and s.success is not None:  # a start that already succeeded: no generation
                ax.plot(start + 0.5, s.initial_utility, "o", color=color, ms=4)
                at_start = True
            r = getattr(s, "refinement", None)
            if r is not None and r["accepted"] and _is_number(r["utility_after"]):
                ax.plot(gens[-1] if len(gens) else start + 0.5, r["utility_after"], "^", color=color, ms=6)
                refined = True
            ax.axvline(start + 0.5, color="0.8", lw=0.8, zorder=0)
            start += len(s.best_per_generation)
        labels = _stage_labels(_drawn_stages(curriculum), total)
        # The title sits above the tallest rotated label: about 4.2 points a character at size 7.
        title_pad += 4.0 + 4.2 * max((len(text) for _, text in labels), default=0)
        for x, text in labels:
            ax.text(
                x + 1,
                1.01,
                text,
                transform=ax.get_xaxis_transform(),
                rotation=90,
                fontsize=7,
                color="0.3",
                ha="center",
                va="bottom",
            )
        ax.set_xlim(0, total + 1)  # room for the labels when few generations (or none) ran
        # Legend entries for the colours drawn only.
        if any(s.success for s in curriculum.stages):
            ax.plot([], [], "-", color="tab:blue", label="curriculum (stage solved)")
        if not all(s.success for s in curriculum.stages):
            ax.plot([], [], "-", color="tab:red", label="curriculum (stage failed)")
        if curriculum.stopped is not None:
            st = curriculum.stopped
            ax.plot(
                [],
                [],
                "-",
                color="tab:gray",
                label=f"curriculum (stage in flight, stopped at its generation {st['generation']})",
            )
        if refined:
            ax.plot([], [], "^", color="0.3", ls="none", label="after gradient refinement")
    if baseline is not None:
        s = _drawn_stages(baseline)[0]
        gens = np.arange(1, len(s.best_per_generation) + 1)
        if s.success is None:
            label = (
                f"baseline ({_height_label(s.env['box_height'])} m box, stopped at generation {len(gens)})"
            )
        else:
            label = f"baseline ({_height_label(s.env['box_height'])} m box{', solved' if s.success else ''})"
        ax.plot(gens, _plottable(s.best_per_generation), "--", color="k", lw=0.7, alpha=0.45)
        ax.plot(
            gens,
            _best_so_far(s.initial_utility, s.best_per_generation),
            "--",
            color="k",
            lw=1.5,
            label=label,
        )
        if not len(s.best_per_generation) and s.success is not None:
            ax.plot(0.5, s.initial_utility, "o", color="k", ms=4)
            at_start = True
        r = getattr(s, "refinement", None)
        if r is not None and r["accepted"] and _is_number(r["utility_after"]):
            ax.plot(len(s.best_per_generation), r["utility_after"], "^", color="k", ms=6)
    if at_start:
        ax.plot([], [], "o", color="0.3", ls="none", ms=4, label="solved by its start (no generation)")
    ax.plot([], [], "-", color="0.3", lw=0.7, alpha=0.45, label="thin: each generation's best member")
    runs = [r for r in (curriculum, baseline) if r is not None]
    gaps = any(np.any(np.isnan(_plottable(st.best_per_generation))) for r in runs for st in _drawn_stages(r))
    xlabel = "generation" + ("; above: each stage's box height, m" if curriculum is not None else "")
    ax.set_xlabel(xlabel + (" (gaps: every member of that generation diverged)" if gaps else ""))
    ax.set_ylabel("best utility J (the search's objective)")
    ax.set_title(title, fontsize=10, pad=title_pad)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def summary_table(result: CurriculumResult) -> str:
    """One screen: stage, height, best utility, solved, generations, time, goal distance, end speed
    (the torso's largest over the settle window, m/s), the time the torso body touched the box (s); with perturbed episodes in
    the objective, the robust score and success rate over a held-out draw of them;
    with a check (``CurriculumConfig.check``), whether the C replay succeeds and
    the success rate over the check's perturbed episodes."""
    robust = any(s.success_rate is not None for s in result.stages)
    checked = any(s.check is not None for s in result.stages)
    extra = f" {'robust J':>9} {'success %':>9}" if robust else ""
    extra += f" {'replay':>6} {'perturbed %':>11}" if checked else ""
    lines = [
        f"{result.run} ({result.backend}, population {result.population})",
        f"{'stage':>5} {'height m':>9} {'best J':>10} {'solved':>7} {'gens':>6} {'time s':>8} {'goal dist m':>11}"
        + f" {'end m/s':>7} {'torso on box s':>14}"
        + extra,
    ]
    for s in result.stages:
        row = (
            f"{s.index:>5} {s.env['box_height']:>9.3f} {s.best_utility:>10.2f} {'yes' if s.success else 'no':>7} "
            f"{s.generations:>6} {s.wall_time:>8.1f} {s.goal_distance:>11.3f}"
            + (f" {s.end_speed:>7.2f}" if s.end_speed is not None else f" {'-':>7}")
            + (f" {s.body_contact_time:>14.2f}" if s.body_contact_time is not None else f" {'-':>14}")
        )
        if robust and s.success_rate is not None:
            row += f" {s.robust_utility:>9.2f} {100 * s.success_rate:>9.0f}"
        if checked:
            replay = (s.check or {}).get("replay")
            perturbed = (s.check or {}).get("perturbed")
            row += f" {('yes' if replay['success'] else 'no') if replay else '-':>6}"
            row += f" {100 * perturbed['success_rate']:>11.0f}" if perturbed else f" {'-':>11}"
        lines.append(row)
    st = result.stopped  # the stage in flight when a stop ended the run
    if st is not None:
        best = "-" if st["best_utility"] is None else f"{st['best_utility']:.2f}"
        lines.append(
            f"{st['stage']:>5} {st['env']['box_height']:>9.3f} {best:>10} {'stopped':>7} "
            f"{st['generation']:>6}  (of {st['generations']}; {st['restarts']} restarts)"
        )
    if st is not None and st.get("polishing") is not None:
        lines.append(f"  stopped inside the polish of stage {st['polishing']['stage']}'s best")
    for p in result.polishes:
        rate = "" if p["success_rate"] is None else f", {100 * p['success_rate']:.0f} % of its episodes"
        lines.append(
            f"  stage {p['stage']} ({p['env']['box_height']:.4g} m) polished after stage {p['failed_stage']} "
            f"failed ({p['generations']} generations, population {p['population']}, {p['wall_time_s']:.1f} s): "
            f"J {p['utility_before']:.2f} -> {p['utility_after']:.2f}{rate}; "
            + (
                "the retry started from it"
                if p["used"]
                else "not a success: the retry started from the unpolished best"
            )
        )
    # A box outside the plan is inserted once; a later stage on the same box (the retry of a failed
    # inserted step, or its re-solve after a backtrack) tries it again.
    inserted, again, seen = [], [], set()
    for s in result.stages:
        if s.planned is None and s.redo_of is None:
            env = tuple(sorted(s.env.items()))  # a retry copies its stage's env: equal, not just close
            (again if env in seen else inserted).append(str(s.index))
            seen.add(env)
    if inserted:
        lines.append(f"  inserted by a split of a failed step: stage {', '.join(inserted)}")
    if again:
        lines.append(f"  an inserted step's box tried again: stage {', '.join(again)}")
    redos = [f"{s.index} (stage {s.redo_of}'s box)" for s in result.stages if s.redo_of is not None]
    if redos:
        lines.append(f"  redone from an earlier start after a backtrack: stage {', '.join(redos)}")
    for s in result.stages:
        r = s.refinement
        if r is not None:
            lines.append(
                f"  stage {s.index} refined ({r['steps']} steps, {r['time_s']:.1f} s): J "
                f"{r['utility_before']:.2f} -> {r['utility_after']:.2f}, smoothness "
                f"{r['smoothness_before']:.3g} -> {r['smoothness_after']:.3g}, "
                + ("kept" if r["accepted"] else "not kept")
                + ("" if r["finite"] else "; stopped at a non-finite gradient")
            )
    status = (
        "solved"
        if result.solved
        else (f"failed at stage {result.failed_stage}" if result.failed_stage is not None else "incomplete")
    )
    if st is not None and not result.solved:
        status = "stopped" + (
            f", failed at stage {result.failed_stage}" if result.failed_stage is not None else ""
        )
    lines.append(
        f"{status}; wall {result.wall_time:.1f} s, compile {result.compile_time:.1f} s, "
        f"{result.env_steps / max(result.wall_time, 1e-9):.3g} env-steps/s"
    )
    return "\n".join(lines)


def _stage_labels(stages, total: int) -> list[tuple[int, str]]:
    """Where the curves' box-height labels go: ``(first generation, text)`` per label.

    A stage that starts within 1.5 % of the axis after the last label (about a label's width; a
    stage of a few generations is a few pixels wide) shares that label, which names its stages'
    boxes: one ("0.10"), two ("0.15, 0.20") or the first and last of three or more ("0.10 … 0.20").
    """
    groups: list[tuple[int, list[str]]] = []
    start = 0
    for s in stages:
        text = _height_label(s.env["box_height"])
        if not groups or start - groups[-1][0] >= 0.015 * total:
            groups.append((start, [text]))
        else:
            groups[-1][1].append(text)
        start += len(s.best_per_generation)
    return [(x, ", ".join(t) if len(t) <= 2 else f"{t[0]} … {t[-1]}") for x, t in groups]


def _height_label(height: float) -> str:
    """A box height in m with two decimals, three where the millimetres need them (0.275)."""
    text = f"{height:.3f}"
    return text[:-1] if text.endswith("0") else text
