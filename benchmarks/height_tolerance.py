"""How far does a found jump's success reach in box height?

    python -m benchmarks.height_tolerance                       # the committed Laikago jumps
    python -m benchmarks.height_tolerance --jump runs/x/best_knots.npz:curriculum_stage2_best_knots@0.10 \\
        --span 0.03 --step 0.005 --out tolerance.json
    python -m benchmarks.height_tolerance --run runs/x --span 0.025 --step 0.0025 --out bands.json
    python -m benchmarks.height_tolerance --run runs/x --knot-noise 0.1 0.01 0.001 --draws 256

Each ``--jump FILE.npz:KEY@HEIGHT`` is one member's ``(N, action_dim)`` knots
and the box height it was found on. Its knots are rolled out, in one batched
call (``mjx_curriculum.height_sweep``), on boxes from ``HEIGHT - span`` to
``HEIGHT + span`` in steps of ``--step`` (those outside the task's range are
dropped), with the utility options and success test of ``--preset`` (default
``fast``) for the task, and the offsets where it succeeds are printed as a row
(``S`` success, ``.`` not). The curriculum's premise is that a stage's best is
close to a solution of the next, taller stage: the band of heights a best
still solves is the most direct measure of that.

``--run RUN`` (repeatable) takes a run's record instead: a run folder
(``metrics.json`` and ``best_knots.npz``, docs/outputs.md) or the stem of a
pair ``RUN_metrics.json`` and ``RUN_knots.npz`` (as in ``benchmarks/results``;
a checkpoint's progress record, with its ``stages`` at the top, is read too).
Every solved curriculum stage on a box of ``--min-height`` or more (0.10 m)
becomes a jump, and its row also says what the run's next stage, which
started from that jump, did (``next``: its box, success and generations;
``None`` for the last stage).

``--knot-noise SIGMA [SIGMA ...]`` also asks how far success reaches in the
knots (``mjx_curriculum.knot_sweep``): each jump's knots plus SIGMA (rad) times
``--draws`` standard normal draws (the same draws for every scale and jump,
from ``--seed``) on its own box; the row's ``knot_noise`` holds the successes
of each scale. A search can widen a jump only where its neighbours succeed too.

Writes JSON (the machine, the options, one row per jump); asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import jax
import numpy as np

import mjx_curriculum as mc
from benchmarks.throughput import machine_info, write_result
from experiments.presets import PRESETS, task_preset

_R = "benchmarks/results/"
# The Laikago jumps in benchmarks/results: the one-run chain's stages (restarts from the start,
# population 256) and the stages of the chain of runs that reached the 0.40 m vault.
DEFAULT_JUMPS = (
    *(
        f"{_R}laikago_h100host_native_256_restart_from_start_knots.npz:curriculum_stage{i}_best_knots@{h}"
        for i, h in enumerate(("0.0", "0.05", "0.10", "0.15", "0.20", "0.25"))
    ),
    f"{_R}laikago_settled_restarts_rA_knots.npz:stage0@0.25",
    f"{_R}laikago_settled_restarts_rA_knots.npz:stage1@0.30",
    f"{_R}laikago_h200host_native_256_settled_knots.npz:s035@0.35",
    f"{_R}laikago_h100host_native_256_retime_maxcontact0.1_0.40m_knots.npz:curriculum_stage0_best_knots@0.40",
)


def preset_task(task_name: str, preset: str) -> tuple[mc.Task, mc.FitnessOptions, float | None]:
    """``task_name``'s task with ``preset``'s success test, its fitness options, and the trunk-contact limit, s."""
    task = mc.tasks.get(task_name)
    limit = task_preset(preset, task.name).get("max_body_contact")
    if limit is not None:
        task = dataclasses.replace(task, max_body_contact=limit)
    return task, mc.FitnessOptions(**PRESETS[preset].get("fitness", {}).get(task.name, {})), limit


def add_native_iterations(p: argparse.ArgumentParser) -> None:
    """``--native-iterations``: C MuJoCo's Newton cap on the native backend (``FitnessOptions.native_iterations``)."""
    p.add_argument(
        "--native-iterations",
        type=int,
        default=mc.NATIVE_ITERATIONS,
        help=f"C MuJoCo's Newton iteration cap on the native backend ({mc.NATIVE_ITERATIONS}, converged "
        "on the box; the recorded native runs ran the scene's 4)",
    )


def parse_jump(spec: str, flag: str = "--jump") -> tuple[str, str, float]:
    """``FILE.npz:KEY@HEIGHT`` -> (file, key, height); ``ValueError`` (naming ``flag``) on a malformed spec."""
    where, sep, height = spec.rpartition("@")
    file, colon, key = where.rpartition(":")
    if not (sep and colon and file and key):
        raise ValueError(f"{flag} must look like FILE.npz:KEY@HEIGHT, got {spec!r}")
    try:
        h = float(height)
    except ValueError:
        raise ValueError(f"{flag} {spec!r}: height {height!r} is not a number") from None
    return file, key, h


def _load(file: str, key: str) -> np.ndarray:
    with np.load(file) as z:
        if key not in z:
            raise ValueError(f"{file} has no array {key!r} (it has: {', '.join(sorted(z.keys()))})")
        return np.asarray(z[key], np.float32)


def run_jumps(run: str, min_height: float) -> list[tuple[str, np.ndarray, float, dict]]:
    """A run record's solved stages on boxes of ``min_height`` m or more: (spec, knots, height, extra)."""
    folder = Path(run)
    if folder.is_dir():
        metrics_file, knots_file = folder / "metrics.json", folder / "best_knots.npz"
    else:
        metrics_file, knots_file = Path(f"{run}_metrics.json"), Path(f"{run}_knots.npz")
    for f in (metrics_file, knots_file):
        if not f.is_file():
            raise ValueError(f"--run {run}: no {f}")
    try:
        record = json.loads(metrics_file.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"--run {run}: {metrics_file} is not JSON ({e})") from None
    stages = (record.get("curriculum") or {}).get("stages", record.get("stages"))
    if not isinstance(stages, list):
        raise ValueError(f"--run {run}: {metrics_file} holds no curriculum stages")
    jumps = []
    for i, stage in enumerate(stages):
        h = float(stage["env"]["box_height"])
        if not stage["success"] or h < min_height - 1e-9:
            continue
        nxt = stages[i + 1] if i + 1 < len(stages) else None
        extra = {
            "run": run,
            "stage": i,
            "next": None
            if nxt is None
            else {
                "box_m": float(nxt["env"]["box_height"]),
                "success": bool(nxt["success"]),
                "generations": int(nxt["generations"]),
            },
        }
        key = f"curriculum_stage{i}_best_knots"
        jumps.append((f"{knots_file}:{key}@{h:.6g}", _load(str(knots_file), key), h, extra))
    return jumps


def _next_note(extra: dict) -> str:
    """What the run's next stage did, for the printed row ("" for a ``--jump``)."""
    if not extra:
        return ""
    nxt = extra["next"]
    if nxt is None:
        return "  next: none"
    outcome = "solved" if nxt["success"] else "failed"
    return f"  next: {nxt['box_m']:.4g} m {outcome} in {nxt['generations']}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="laikago_jump", choices=mc.tasks.names())
    p.add_argument(
        "--jump",
        action="append",
        help="FILE.npz:KEY@HEIGHT, repeatable (default: the committed Laikago jumps)",
    )
    p.add_argument(
        "--run",
        action="append",
        help="a run folder or a benchmarks/results stem (RUN_metrics.json, RUN_knots.npz), repeatable: "
        "its solved stages, and what the next stage did",
    )
    p.add_argument("--min-height", type=float, default=0.10, help="with --run: the lowest box, m (0.10)")
    p.add_argument("--span", type=float, default=0.03, help="largest offset either side, m (0.03)")
    p.add_argument("--step", type=float, default=0.005, help="offset step, m (0.005)")
    p.add_argument("--backend", default="native", choices=["native", "mjx"])
    p.add_argument("--preset", default="fast", help="the utility options and success test (fast)")
    p.add_argument("--num-points", type=int, default=None, help="N (default: from the knots)")
    p.add_argument(
        "--knot-noise",
        type=float,
        nargs="+",
        help="also roll out each jump's knots plus SIGMA rad times --draws normal draws on its own box, "
        "per SIGMA, and count the successes",
    )
    p.add_argument("--draws", type=int, default=256, help="with --knot-noise: draws per scale (256)")
    p.add_argument("--seed", type=int, default=0, help="with --knot-noise: the draws' seed (0)")
    add_native_iterations(p)
    p.add_argument("--out", type=Path, default=Path(f"{_R}height_tolerance.json"))
    args = p.parse_args(argv)

    def fail(message: str) -> int:
        print(f"error: {message}", file=sys.stderr)
        return 2

    if not (np.isfinite(args.span) and args.span >= 0):
        return fail(f"--span must be >= 0, got {args.span}")
    if not (np.isfinite(args.step) and args.step > 0):
        return fail(f"--step must be > 0, got {args.step}")
    if args.knot_noise is not None and not all(np.isfinite(s) and s >= 0 for s in args.knot_noise):
        return fail(f"--knot-noise scales must be finite and >= 0, got {args.knot_noise}")
    if args.draws < 1:
        return fail(f"--draws must be >= 1, got {args.draws}")
    if args.preset not in PRESETS:
        return fail(f"unknown preset {args.preset!r}; valid presets: {', '.join(PRESETS)}")
    if args.native_iterations < 1:
        return fail(f"--native-iterations must be >= 1, got {args.native_iterations}")
    task, options, limit = preset_task(args.task, args.preset)
    options = dataclasses.replace(options, native_iterations=args.native_iterations)
    if not (np.isfinite(args.min_height) and args.min_height >= 0):
        return fail(f"--min-height must be >= 0, got {args.min_height}")
    default = list(DEFAULT_JUMPS) if task.name == "laikago_jump" and not args.run else []
    specs = args.jump or default
    if not specs and not args.run:
        return fail(f"no default jumps for {task.name}: pass --jump FILE.npz:KEY@HEIGHT or --run RUN")
    try:
        jumps = [(spec, *parse_jump(spec)) for spec in specs]
        loaded = [(spec, _load(file, key), h, {}) for spec, file, key, h in jumps]
        for run in args.run or ():
            loaded += run_jumps(run, args.min_height)
    except (ValueError, OSError, KeyError, TypeError) as e:
        return fail(str(e) if not isinstance(e, KeyError) else f"a stage record lacks {e}")
    if not loaded:
        return fail(f"no solved stage on a box of {args.min_height} m or more in --run {', '.join(args.run)}")
    try:  # a run searched through the independent action map holds 12-D knots
        task, lifted = mc.tasks.match_knots(task, [k for _, k, _, _ in loaded])
    except ValueError as e:
        return fail(str(e))
    loaded = [(spec, k, h, extra) for (spec, _, h, extra), k in zip(loaded, lifted, strict=True)]
    n = args.num_points or loaded[0][1].shape[0]
    for spec, knots, h, _ in loaded:
        if knots.shape != (n, task.action_dim):
            return fail(f"{spec}: knots must have shape ({n}, {task.action_dim}), got {knots.shape}")
        if not 0 <= h <= task.max_box_height:
            return fail(f"{spec}: height must be in [0, {task.max_box_height}] m")
    steps = int(np.floor(args.span / args.step + 1e-9))
    offsets = args.step * np.arange(-steps, steps + 1)
    fitness = mc.make_fitness(task, n, args.backend, options=options)
    rows = []
    print(f"box m   offsets, m: {' '.join(f'{o:+.3f}' for o in offsets)}")
    for spec, knots, h, extra in loaded:
        r = mc.height_sweep(fitness, knots, h, offsets)
        marks = {round(o, 9): "S" if s else "." for o, s in zip(r["offsets_m"], r["success"], strict=True)}
        line = " ".join(f"{marks.get(round(o, 9), ' '):>6}" for o in offsets)
        print(f"{h:5.3f} {' ' * 12}{line}  band {r['band_m']}{_next_note(extra)}  {spec}", flush=True)
        row = {"jump": spec, "height_m": h, **extra, **r}
        if args.knot_noise is not None:
            ks = mc.knot_sweep(jax.random.PRNGKey(args.seed), fitness, knots, h, args.knot_noise, args.draws)
            counts = ", ".join(f"{s:g}: {c}" for s, c in zip(ks["sigmas"], ks["successes"], strict=True))
            print(f"{'':5} knot noise, rad: successes of {args.draws}: {counts}", flush=True)
            row["knot_noise"] = ks
        rows.append(row)
    result = {
        "task": task.name,
        "backend": fitness.backend,
        "preset": args.preset,
        "fitness_options": dataclasses.asdict(options),
        "max_body_contact_s": None if limit is None else float(limit),
        "span_m": args.span,
        "step_m": args.step,
        "knot_noise": None
        if args.knot_noise is None
        else {"sigmas": args.knot_noise, "draws": args.draws, "seed": args.seed},
        "machine": machine_info(),
        "rows": rows,
    }
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
