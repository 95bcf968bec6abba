"""Where do a run's solved jumps end: off the box, or with feet still on it?

    python -m benchmarks.end_pose                              # every Laikago record in benchmarks/results
    python -m benchmarks.end_pose --run runs/x --out end_pose.json
    python -m benchmarks.end_pose --task half_cheetah_jump --run benchmarks/results/cheetah_h100_fast_preset

The success test asks the torso to settle upright at the goal beyond the box,
and times only the torso's contact with the box: a robot whose trunk reaches
the goal while its hind feet still stand on a low box passes it. This study
replays every solved curriculum stage's best (``--run``, repeatable: a run
folder or a ``benchmarks/results`` stem, read as ``benchmarks.height_tolerance``
reads them; a best that an earlier record holds too, knots and box alike, only
once) on its own box under ``--preset``'s utility and success test (native
backend: C MuJoCo in float64), sets the model to the rollout's last state, and
lists the geoms that touch the box there (``touching_box``, from
``mjx_curriculum.check.touching_box``: the names of the robot's geoms in
contact with the obstacle geom; null for a rollout that diverged). A jump that
ends off the box has none. ``end_box_gap_m`` is the fitness's own measure of
that state (``Metrics.end_box_gap``), which ``--end-off-box`` (``Task.end_off_box``)
tests; ``succeed_end_off_box`` counts the successes that would pass it. Boxes below ``--min-height`` (default 0.01 m: flat ground's sunk slab)
are skipped.

The replay is C MuJoCo's, so a stage found on MJX may score differently here
(``success_here`` against the record's ``success``): open-loop jumps are chaotic.

Writes JSON (the machine, the options, one row per solved stage); asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

import mjx_curriculum as mc
from benchmarks.height_tolerance import add_native_iterations, preset_task, run_jumps
from benchmarks.throughput import machine_info, write_result
from experiments.presets import PRESETS

_R = "benchmarks/results/"


def default_runs(task_name: str, folder: str | Path) -> list[str]:
    """The stems in ``folder`` of ``task_name``'s curriculum records (metrics and knots both there)."""
    prefix = {"laikago_jump": "laikago", "half_cheetah_jump": "cheetah"}[task_name]
    stems = []
    for metrics in sorted(Path(folder).glob(f"{prefix}*_metrics.json")):
        stem = str(metrics)[: -len("_metrics.json")]
        if not Path(f"{stem}_knots.npz").is_file():
            continue
        try:
            record = json.loads(metrics.read_text())
        except json.JSONDecodeError:
            continue
        # A run's metrics, or a checkpoint's progress record with its stages at the top.
        if isinstance(record, dict) and (
            (record.get("curriculum") or {}).get("stages") or record.get("stages")
        ):
            stems.append(stem)
    return stems


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="laikago_jump", choices=mc.tasks.names())
    p.add_argument(
        "--run",
        action="append",
        help="a run folder or a benchmarks/results stem (RUN_metrics.json, RUN_knots.npz), repeatable "
        "(default: every curriculum record of the task in benchmarks/results)",
    )
    p.add_argument("--min-height", type=float, default=0.01, help="the lowest box, m (0.01)")
    p.add_argument("--preset", default="fast", help="the utility options and success test (fast)")
    add_native_iterations(p)
    p.add_argument("--out", type=Path, default=Path(f"{_R}end_pose.json"))
    args = p.parse_args(argv)

    def fail(message: str) -> int:
        print(f"error: {message}", file=sys.stderr)
        return 2

    if not (np.isfinite(args.min_height) and args.min_height >= 0):
        return fail(f"--min-height must be >= 0, got {args.min_height}")
    if args.preset not in PRESETS:
        return fail(f"unknown preset {args.preset!r}; valid presets: {', '.join(PRESETS)}")
    if args.native_iterations < 1:
        return fail(f"--native-iterations must be >= 1, got {args.native_iterations}")
    task, options, limit = preset_task(args.task, args.preset)
    options = dataclasses.replace(options, native_iterations=args.native_iterations)
    runs = args.run or default_runs(task.name, _R)
    if not runs:
        return fail(f"no curriculum records of {task.name} in {_R}: pass --run RUN")
    jumps = []
    for run in runs:
        try:
            jumps += run_jumps(run, args.min_height)
        except (ValueError, OSError, TypeError, KeyError) as e:
            message = str(e) if not isinstance(e, KeyError) else f"a stage record lacks {e}"
            if args.run:
                return fail(message)
            # A default record in another layout (an older run's arrays) is passed over, and said so.
            print(f"skipped {run}: {message}", file=sys.stderr)
    if not jumps:
        return fail(f"no solved stage on a box of {args.min_height} m or more in --run {', '.join(runs)}")
    try:  # a run searched through the independent action map holds 12-D knots
        task, lifted = mc.tasks.match_knots(task, [k for _, k, _, _ in jumps])
    except ValueError as e:
        return fail(str(e))
    jumps = [(spec, k, h, extra) for (spec, _, h, extra), k in zip(jumps, lifted, strict=True)]
    fitnesses = {}
    rows = []
    seen = set()
    for spec, knots, h, extra in jumps:
        # One jump, one row: records that share a run's first stages (a resumed run's) hold the same knots.
        fingerprint = (round(h, 9), knots.tobytes())
        if fingerprint in seen:
            continue
        seen.add(fingerprint)
        if knots.ndim != 2 or knots.shape[1] != task.action_dim:
            return fail(f"{spec}: knots must have shape (N, {task.action_dim}), got {knots.shape}")
        if not 0 <= h <= task.max_box_height:
            return fail(f"{spec}: height must be in [0, {task.max_box_height}] m")
        n = knots.shape[0]
        if n not in fitnesses:
            fitnesses[n] = mc.make_fitness(task, n, "native", options=options)
        env = mc.EnvParams(box_height=h)
        m = fitnesses[n].metrics(knots[None], env)
        final = np.asarray(m.final_qpos[0])
        touching = None if bool(m.diverged[0]) else mc.check.touching_box(task, env, final)
        row = {
            "jump": spec,
            "run": extra["run"],
            "stage": extra["stage"],
            "height_m": h,
            "success_here": bool(m.success[0]),
            "utility_here": float(m.utility[0]),
            "goal_distance_m": float(m.goal_distance[0]),
            "torso_end_m": [float(v) for v in final[:3]],
            "touching_box": touching,
            # The fitness's own measure of the same state (Task.robot_box_gap; --end-off-box tests it).
            "end_box_gap_m": None if touching is None else float(m.end_box_gap[0]),
        }
        rows.append(row)
        where = "diverged" if touching is None else ", ".join(touching) or "off the box"
        print(f"{h:6.4f} m  success here {row['success_here']!s:5}  end: {where}  {spec}", flush=True)
    off = [r for r in rows if r["success_here"] and not r["touching_box"]]
    on = [r for r in rows if r["success_here"] and r["touching_box"]]
    print(
        f"of {len(on) + len(off)} bests that succeed here, {len(on)} end touching the box, {len(off)} off it"
    )
    gap = mc.tasks.BODY_CONTACT_GAP
    strict = [r for r in on + off if r["end_box_gap_m"] > gap]
    # Where the fitness's gap and C MuJoCo's contacts disagree (a contact distance between 0 and 1 mm).
    disagree = [r for r in on + off if (r["end_box_gap_m"] > gap) == bool(r["touching_box"])]
    print(f"{len(strict)} of them pass --end-off-box; the gap and the contacts disagree on {len(disagree)}")
    result = {
        "task": task.name,
        "backend": "native",
        "preset": args.preset,
        "fitness_options": dataclasses.asdict(options),
        "max_body_contact_s": None if limit is None else float(limit),
        "min_height_m": args.min_height,
        "machine": machine_info(),
        "succeed_here": len(on) + len(off),
        "succeed_touching_box": len(on),
        "succeed_end_off_box": len(strict),
        "gap_contacts_disagree": len(disagree),
        "rows": rows,
    }
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
