"""Does a found jump replay? The same knots evaluated again, in other batches and in float64 C.

    python -m benchmarks.replay --knots runs/x/best_knots.npz:curriculum_stage2_best_knots \\
        --height 0.10 --backends mjx native --repeats 5 --batch 2048 --out replay.json
    XLA_FLAGS=--xla_gpu_deterministic_ops=true python -m benchmarks.replay ... --tag deterministic

Open-loop, contact-rich jumps are chaotic: a difference in the last bit of one
control or one contact force can end the jump elsewhere. This measures how
often the same knots give the same outcome: ``--repeats`` evaluations alone
(a population of one), ``--repeats`` evaluations as member 0 of a population of
``--batch`` (the other members random, as in a search), one plain float64
``mj_step`` replay (its controls decoded once more, outside ``jit``, the box
height in float64), and, with the native backend, one ``mj_step`` replay of the
controls a native evaluation applied (``mjx_curriculum.check.replay_controls``:
it should repeat that evaluation exactly). For each: utility, success and final
torso position, and the count of distinct outcomes. Writes JSON; asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import jax
import numpy as np

import mjx_curriculum as mc
from benchmarks.height_tolerance import add_native_iterations
from benchmarks.throughput import write_result
from mjx_curriculum import _native


def _load(spec: str) -> np.ndarray:
    file, _, key = spec.rpartition(":")
    with np.load(file) as z:
        return np.asarray(z[key], np.float32)


def _row(metrics, index: int = 0) -> dict:
    return {
        "utility": float(metrics.utility[index]),
        "success": bool(metrics.success[index]),
        "final_position": np.round(np.asarray(metrics.final_position[index], np.float64), 4).tolist(),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="laikago_jump")
    p.add_argument("--knots", required=True, help="FILE.npz:KEY holding (N, action_dim) knots")
    p.add_argument("--height", type=float, required=True, help="box height, m")
    p.add_argument("--backends", nargs="+", default=["mjx", "native"], choices=["mjx", "native"])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--batch", type=int, default=256, help="population the knots are member 0 of")
    p.add_argument("--spread", type=float, default=0.3, help="std of the other members around the knots")
    p.add_argument("--orientation-weight", type=float, default=1.0)
    p.add_argument("--joint-weight", type=float, default=1.0)
    p.add_argument("--duration", type=float, default=None, help="override the episode length, s")
    add_native_iterations(p)
    p.add_argument("--tag", default="", help="label stored with the result (e.g. the XLA flags)")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/replay.json"))
    args = p.parse_args(argv)
    if args.repeats < 1 or args.batch < 2 or args.native_iterations < 1:
        print("error: --repeats and --native-iterations must be >= 1 and --batch >= 2", file=sys.stderr)
        return 2
    try:
        task = mc.tasks.get(args.task)
        knots = _load(args.knots)
        if knots.ndim == 2:  # a run searched through the independent action map holds 12-D knots
            task, (knots,) = mc.tasks.match_knots(task, [knots])
    except (ValueError, OSError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if knots.ndim != 2 or knots.shape[1] != task.action_dim:
        print(f"error: --knots must hold (N, {task.action_dim}) knots, got {knots.shape}", file=sys.stderr)
        return 2
    if args.duration is not None:
        task = dataclasses.replace(task, duration=args.duration)
    options = mc.FitnessOptions(
        orientation_weight=args.orientation_weight,
        joint_weight=args.joint_weight,
        native_iterations=args.native_iterations,
    )
    rng = np.random.default_rng(0)
    result = {
        "task": task.name,
        "knots": args.knots,
        "height": args.height,
        "tag": args.tag,
        "native_iterations": args.native_iterations,
        "device_kind": jax.devices()[0].device_kind,
        "backends": {},
    }
    for backend in args.backends:
        fitness = mc.make_fitness(task, knots.shape[0], backend, options=options)
        evaluate = jax.jit(fitness.metrics)
        rows = {"alone": [], f"member_0_of_{args.batch}": []}
        t0 = time.perf_counter()
        for _ in range(args.repeats):
            rows["alone"].append(_row(evaluate(knots[None], args.height)))
        for _ in range(args.repeats):
            others = knots + args.spread * rng.standard_normal((args.batch - 1, *knots.shape))
            batch = np.concatenate([knots[None], others.astype(np.float32)])
            rows[f"member_0_of_{args.batch}"].append(_row(evaluate(batch, args.height)))
        entry = {"seconds": time.perf_counter() - t0}
        for name, rs in rows.items():
            outcomes = {(r["success"], tuple(r["final_position"])) for r in rs}
            entry[name] = {
                "rows": rs,
                "distinct_outcomes": len(outcomes),
                "success_rate": float(np.mean([r["success"] for r in rs])),
            }
            utilities = " ".join(f"{r['utility']:.2f}" for r in rs)
            print(
                f"{backend:<6} {name:<18} success {entry[name]['success_rate']:.2f} "
                f"distinct {len(outcomes)}/{len(rs)} utilities {utilities}",
                flush=True,
            )
        result["backends"][backend] = entry
    basis = mc.make_basis(knots.shape[0], task.duration, task.control_dt)
    ctrl = np.asarray(task.action_to_ctrl(mc.decode(basis, knots[None])))[0]
    # At the native backend's solver cap: the float64 reference of that backend.
    cap = args.native_iterations
    qpos = _native.mj_step_qpos(task, ctrl, iterations=cap, env=mc.EnvParams(box_height=args.height))
    final = qpos[-1]
    c_row = {
        "success": bool(task.trajectory_success(qpos)),
        "final_position": np.round(np.asarray(task.torso_position(final), np.float64), 4).tolist(),
    }
    result["float64_mj_step"] = c_row
    print(f"float64 mj_step          success {c_row['success']} final {c_row['final_position']}")
    if "native" in args.backends:
        fitness = mc.make_fitness(task, knots.shape[0], "native", options=options)
        m = jax.jit(lambda k: fitness.metrics(k, args.height, trajectory=True))(knots[None])
        qpos = mc.check.replay_controls(task, np.asarray(m.controls[0]), args.height, iterations=cap)
        scored = np.asarray(m.trajectory[0])
        s_row = {
            "success": bool(task.trajectory_success(qpos)),
            "final_position": np.round(np.asarray(task.torso_position(qpos[-1]), np.float64), 4).tolist(),
            "max_abs_qpos_difference": float(np.max(np.abs(qpos.astype(np.float32) - scored))),
        }
        result["scored_controls_mj_step"] = s_row
        print(
            f"scored controls mj_step  success {s_row['success']} final {s_row['final_position']} "
            f"max |qpos - native evaluation's| {s_row['max_abs_qpos_difference']:.3g}"
        )
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
