"""What lies around a jump: where random perturbations of its knots end on a box, and what they score.

    python -m benchmarks.neighbourhood --jump FILE.npz:KEY@0.35 --box 0.375 --sigma 0.1 --draws 512

A curriculum stage starts CMA-ES at the stage below's jump with step size
sigma, so its first generation is such a cloud of draws: the jump's knots plus
``--sigma`` rad times standard normal draws (``--draws`` of them, seed
``--seed``), each rolled out on the ``--box`` m box with the preset's utility
and success test (``--preset``, default ``fast``). Each draw's end is put in
one class, by the torso's final position against the box (``Task.box_near_x``
and ``Task.box_far_x``) and its final tilt (the success test's upright angle):

- ``success``: the task's success test;
- ``before``: the torso ends in front of the box's near face;
- ``on_box``: over the box, between its faces;
- ``beyond_upright``: past its far face and upright, but not a success;
- ``beyond_fallen``: past its far face, tilted past the upright angle;
- ``diverged``: the simulation blew up.

Per class the count and the highest and median utility are printed and
written as JSON, with the unperturbed jump's own row: what CMA-ES's first
ranking sees. Knots of either action map (``--action-map independent`` draws
in the 12-D map) are read. Asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import mjx_curriculum as mc
from benchmarks.height_tolerance import add_native_iterations, parse_jump, preset_task
from benchmarks.throughput import machine_info, write_result

CLASSES = ("success", "before", "on_box", "beyond_upright", "beyond_fallen", "diverged")


def classify(task: mc.Task, metrics: mc.Metrics) -> np.ndarray:
    """Each member's class, an index into :data:`CLASSES`: ``(pop,)`` int."""
    x = np.asarray(metrics.final_position)[:, 0]
    upright = np.asarray(metrics.uprightness) >= np.cos(task.upright_angle)
    out = np.where(x < task.box_near_x, 1, np.where(x <= task.box_far_x, 2, np.where(upright, 3, 4)))
    out = np.where(np.asarray(metrics.success), 0, out)
    return np.where(np.asarray(metrics.diverged), 5, out)


def summarise(task: mc.Task, metrics: mc.Metrics) -> dict:
    """Per class of :data:`CLASSES`: its count, highest and median utility (``None`` for an empty class)."""
    cls = classify(task, metrics)
    utility = np.asarray(metrics.utility, np.float64)
    rows = {}
    for i, name in enumerate(CLASSES):
        u = utility[cls == i]
        rows[name] = {
            "count": int(u.size),
            "best_utility": float(u.max()) if u.size else None,
            "median_utility": float(np.median(u)) if u.size else None,
        }
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="laikago_jump", choices=mc.tasks.names())
    p.add_argument("--jump", required=True, help="FILE.npz:KEY@HEIGHT: the jump and the box it was found on")
    p.add_argument("--box", type=float, required=True, help="the box the draws are rolled out on, m")
    p.add_argument("--sigma", type=float, default=0.1, help="step size of the draws, rad (0.1)")
    p.add_argument("--draws", type=int, default=512, help="perturbed members (512)")
    p.add_argument("--batch", type=int, default=128, help="members per fitness call (128)")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws (0)")
    p.add_argument(
        "--action-map",
        choices=mc.tasks.ACTION_MAPS,
        default="mirrored",
        help="draw in this map's knots; mirrored knots are carried to 'independent' exactly (mirrored)",
    )
    p.add_argument("--backend", default="native", choices=["native", "mjx"])
    p.add_argument("--preset", default="fast", help="the utility options and success test (fast)")
    add_native_iterations(p)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/neighbourhood.json"))
    args = p.parse_args(argv)

    def fail(message: str) -> int:
        print(f"error: {message}", file=sys.stderr)
        return 2

    if not (np.isfinite(args.sigma) and args.sigma >= 0):
        return fail(f"--sigma must be finite and >= 0, got {args.sigma}")
    if args.draws < 1 or args.batch < 1:
        return fail(f"--draws and --batch must be >= 1, got {args.draws} and {args.batch}")
    if args.native_iterations < 1:
        return fail(f"--native-iterations must be >= 1, got {args.native_iterations}")
    task, options, _ = preset_task(args.task, args.preset)
    if not (np.isfinite(args.box) and 0 <= args.box <= task.max_box_height):
        return fail(f"--box must be in [0, {task.max_box_height}] m, got {args.box}")
    options = dataclasses.replace(options, native_iterations=args.native_iterations)
    try:
        file, key, found_on = parse_jump(args.jump)
        with np.load(file) as z:
            if key not in z:
                raise ValueError(f"{file} has no array {key!r} (it has: {', '.join(sorted(z.keys()))})")
            knots = np.asarray(z[key], np.float32)
        if knots.ndim != 2:
            raise ValueError(f"{args.jump}: knots must be (N, action_dim), got {knots.shape}")
        task, (knots,) = mc.tasks.match_knots(task, [knots])
        if args.action_map == "independent" and mc.tasks.action_map(task) != "independent":
            task, lift = mc.tasks.with_action_map(task, "independent")
            knots = (knots @ lift.T).astype(np.float32)
    except (ValueError, OSError, KeyError) as e:
        return fail(str(e))
    fitness = mc.make_fitness(task, knots.shape[0], args.backend, options=options)
    evaluate = jax.jit(fitness.metrics)
    draws = knots + args.sigma * np.random.default_rng(args.seed).standard_normal((args.draws, *knots.shape))
    draws = np.concatenate([knots[None], draws.astype(np.float32)])
    parts = [
        evaluate(jnp.asarray(draws[i : i + args.batch]), args.box) for i in range(0, len(draws), args.batch)
    ]
    metrics = jax.tree.map(lambda *xs: np.concatenate(xs), *parts)
    own = jax.tree.map(lambda x: x[:1], metrics)
    rest = jax.tree.map(lambda x: x[1:], metrics)
    start_class = CLASSES[int(classify(task, own)[0])]
    rows = summarise(task, rest)
    print(
        f"{args.jump} on the {args.box} m box: the jump itself J {float(own.utility[0]):.2f} ({start_class}); "
        f"{args.draws} draws at sigma {args.sigma} rad ({task.action_dim}-D map)"
    )
    print(f"{'class':<15} {'count':>6} {'best J':>9} {'median J':>9}")
    for name, r in rows.items():
        best = "" if r["best_utility"] is None else f"{r['best_utility']:9.2f}"
        median = "" if r["median_utility"] is None else f"{r['median_utility']:9.2f}"
        print(f"{name:<15} {r['count']:>6} {best:>9} {median:>9}")
    result = {
        "machine": machine_info(),
        "options": {
            "jump": args.jump,
            "found_on_m": found_on,
            "box_m": args.box,
            "sigma": args.sigma,
            "draws": args.draws,
            "seed": args.seed,
            "action_map": mc.tasks.action_map(task),
            "backend": args.backend,
            "preset": args.preset,
            "native_iterations": args.native_iterations,
        },
        "jump": {"utility": float(own.utility[0]), "class": start_class},
        "classes": rows,
    }
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
