"""The experiments' presets: ``paper``, ``fast`` and ``quick``, by field.

A preset fills every field of the run's configuration that no flag sets. ``fast``
holds separate population / generation splits for the MJX and the native
backend, utility options per task (``fitness``) and task options (``task``:
retimed stage starts, restarts on stagnation, the success test's contact
limit, the stages' box heights, and a task's own population / generation
split per backend, which beats the backend's). The README's preset table says what each costs and what it solved.
"""

from __future__ import annotations

__all__ = ["PRESETS", "task_preset"]

PRESETS = {
    # The paper: M = 9, K = 1000, N = 20, CMA-ES's default population (18 for 120 parameters).
    "paper": {"generations": 1000, "population": None, "sigma": 0.3, "num_points": 20},
    # Time to solve, measured (benchmarks/results/README.md): on one H100, population 2048 solved the
    # Laikago's flat stage in 25 generations; each stage ends once its best member succeeds.
    # Native: what a CPU host can afford (64 x 150 solved the Laikago's flat stage on 2 cores).
    "fast": {
        "mjx": {"generations": 60, "population": 2048, "checkpoint_every": 5},
        "native": {"generations": 150, "population": 64, "checkpoint_every": 10},
        # Under the settled-end success test, sigma 0.3 around the home pose tips almost every
        # Laikago member over, and it solved 2 of 13 cheetah stages where 0.1 solved 11 (docs/RESULTS.md).
        "sigma": 0.1,
        # Large populations let CMA-ES's step size run away (benchmarks/NOTES.md, items 5 and 7):
        # the step size may shrink but never grow past its start.
        "cap_at_sigma": True,
        "stop_when_solved": True,
        "num_points": 20,
        # What got furthest under the settled-end test (docs/RESULTS.md). Laikago: twice the
        # orientation weight keeps it upright, a quarter of the joint weight lets it fold its legs over
        # the box, the final-state weight moves it toward the goal at all, the settle weight asks it to
        # stand there for the last 0.5 s, and the tilt penalty rules out somersaults.
        # The speed penalty asks for a settled landing, the contact penalty and the 0.1 s limit on the
        # trunk touching the box rule out lying on it and sliding off, and retimed stage starts and
        # restarts on stagnation are what carried the Laikago from 0.35 to 0.40 m (docs/RESULTS.md).
        "fitness": {
            "laikago_jump": {
                "orientation_weight": 2.0,
                "joint_weight": 0.25,
                "final_weight": 10.0,
                "settle_weight": 20.0,
                "tilt_penalty": 100.0,
                "speed_penalty": 10.0,
                "contact_penalty": 10.0,
            },
            "half_cheetah_jump": {"settle_weight": 20.0},
        },
        # A failed stage's best, retimed, solved two of four failed Laikago stages (docs/RESULTS.md).
        # Restarts from the stage's start (a fresh attempt, not a return into the stage's local
        # optimum) carried one run from flat ground to 0.25 m, and a rise tolerance of 1 restarts a
        # best that only creeps up; no Laikago jump over a box of 0.10 m or more tolerates 5 mm of
        # box height, and steps of 25 mm above 0.25 m solved the 0.275 to 0.40 m boxes where steps
        # of 50 mm had failed (docs/RESULTS.md). Two runs of all of it from flat ground: 0.25, 0.10 m not;
        # the seed that stopped at 0.10 m, with a failed step split (0.075 m inserted), solved 0.10 m.
        # Seed 2's splits below a failed 0.30 m (6, 3 and 1.6 mm steps) each spent 300 generations and
        # solved nothing; every split that helped inserted a step of at least 12.5 mm.
        # A task's own population / generation split beats the backend's.
        "task": {
            "laikago_jump": {
                "retime": 5,
                "retime_failed": True,
                "restart_patience": 50,
                "restart_from": "start",
                "restart_tol": 1.0,
                "max_body_contact": 0.1,
                "split_failed": 6,
                "split_min_step": 0.0125,
                "heights": (0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.275, 0.30, 0.325, 0.35, 0.375, 0.40),
                "native": {"generations": 300, "population": 256},
                "mjx": {"generations": 300},
            }
        },
    },
    # A real but small run, every stage attempted: about 3 minutes on a 2-core CPU (native backend).
    "quick": {
        "generations": 30,
        "population": 32,
        "stages": 3,
        "sigma": 0.3,
        "num_points": 20,
        "continue_on_failure": True,
    },
}


def task_preset(preset: str, task_name: str) -> dict:
    """The preset's options for one task (stage starts, restarts, the success test's contact limit)."""
    return PRESETS.get(preset, {}).get("task", {}).get(task_name, {})
