"""The experiments' flags: one parser for every task, each flag's help a line a user can act on.

Presets and their values live in :mod:`experiments.presets`; :mod:`experiments._cli` resolves the
parsed flags into a configuration.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# Below this many rollouts a generation, MJX on a GPU is latency-bound (2000 sequential steps for
# the Laikago) and MuJoCo's C rollout on the host's cores is faster: on one H100 with 16 host cores
# the two were equal at about 1024 Laikago members (benchmarks/NOTES.md item 12), and the quick
# preset's 32 members took about 3 s a generation on MJX against 0.6 s on a 2-core CPU (item 31).
AUTO_MJX_MIN_ROLLOUTS = 1024


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one clear line, exit code 2
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser(task_name: str, description: str) -> argparse.ArgumentParser:
    p = _Parser(
        prog=f"python -m experiments.{task_name.replace('_jump', '')}_jump",
        description=description,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--preset",
        default="fast",
        help="paper, fast (default) or quick; flags below override it. fast also sets sigma 0.1 and "
        "options per task (Laikago: orientation 2, joints 0.25, final +10, settle +20, tilt penalty "
        "100, speed penalty 10, contact penalty 10, max body contact 0.1 s, retime 5 (a failed best "
        "too), restart patience 50 from the stage's start with a rise tolerance of 1, up to 6 splits "
        "of a failed step (none below 12.5 mm), 12 stages in 50 then 25 mm steps, 300 generations, "
        "native population 256; cheetah: settle +20); paper and quick keep the paper's utility",
    )
    p.add_argument(
        "--stages",
        type=int,
        help="number of curriculum stages M, evenly spaced (replaces the preset's heights)",
    )
    p.add_argument(
        "--heights",
        type=float,
        nargs="+",
        help="box height per stage, m (non-decreasing; replaces the preset's)",
    )
    p.add_argument("--generations", type=int, help="CMA-ES generations per stage K")
    p.add_argument("--population", type=int, help="members per generation (>= 2)")
    p.add_argument("--sigma", type=float, help="initial step size at each stage start, knot units")
    p.add_argument("--sigma-max", type=float, help="upper bound on the step size (CMA_ES, Sep_CMA_ES)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--backend",
        default="auto",
        help="auto (default: mjx on a GPU or TPU when a generation has at least "
        f"{AUTO_MJX_MIN_ROLLOUTS} rollouts, else native), mjx or native",
    )
    p.add_argument(
        "--mjx-impl",
        choices=["jax", "warp"],
        help="the MJX backend's physics: jax (default, MJX's XLA implementation) or warp "
        "(MuJoCo Warp's CUDA kernels; needs warp-lang: pip install 'mjx_curriculum[warp]')",
    )
    p.add_argument("--strategy", default="CMA_ES", help="CMA_ES, Sep_CMA_ES or SNES")
    p.add_argument("--num-points", type=int, help="RBF target points N per action dimension")
    p.add_argument(
        "--checkpoint-every",
        type=int,
        help="generations between checkpoints (default: per stage, or 10 with --stop-when-solved)",
    )
    p.add_argument(
        "--position-weight", type=float, help="utility weight of the torso position error (paper preset 1)"
    )
    p.add_argument(
        "--orientation-weight", type=float, help="utility weight of the orientation error (paper preset 1)"
    )
    p.add_argument(
        "--joint-weight", type=float, help="utility weight of the joint-angle error (paper preset 1)"
    )
    p.add_argument(
        "--final-weight",
        type=float,
        help="extra weight of the final state's error, in sampled states (paper preset 0: the paper's sum)",
    )
    p.add_argument(
        "--settle-weight",
        type=float,
        help="extra weight spread over the states of the last settle_time (0.5 s) of the episode, in "
        "sampled states in all: rewards standing at the goal, as the success test asks (paper preset 0)",
    )
    p.add_argument(
        "--tilt-penalty",
        type=float,
        help="subtracted from the utility per unit of cos(tilt) below cos(90 deg) at the torso's "
        "worst moment: discourages somersaults (paper preset 0)",
    )
    p.add_argument(
        "--speed-penalty",
        type=float,
        help="subtracted from the utility per m/s by which the torso's largest speed over the last "
        "0.5 s exceeds the success test's 0.5 m/s: asks for a settled end (paper preset 0)",
    )
    p.add_argument(
        "--contact-penalty",
        type=float,
        help="subtracted from the utility per second that the torso (not the legs) touches the box: "
        "asks for a jump, not a crawl over it (paper preset 0)",
    )
    p.add_argument(
        "--end-box-penalty",
        type=float,
        help="subtracted from the utility per metre that the robot ends closer to the box than 0.05 m: "
        "tells the search what --end-off-box tests (default 0)",
    )
    p.add_argument(
        "--episodes",
        type=int,
        help="R: score each member over R perturbed episodes (default 1, the nominal one; "
        "see --height-noise, --friction-noise, --force-noise)",
    )
    p.add_argument("--height-noise", type=float, help="box height perturbation of each episode, +- m")
    p.add_argument("--friction-noise", type=float, help="relative friction perturbation, +- (e.g. 0.05)")
    p.add_argument("--force-noise", type=float, help="relative actuator force-limit perturbation, +-")
    p.add_argument("--mass-noise", type=float, help="relative torso mass (and inertia) perturbation, +-")
    p.add_argument("--robust-score", help="mean (default) or quantile of a member's episode utilities")
    p.add_argument("--robust-quantile", type=float, help="the quantile for --robust-score quantile (0.25)")
    p.add_argument(
        "--robust-gate",
        action="store_true",
        default=None,
        help="also roll out the nominal episode and rank every member that fails it below every member "
        "that passes it: widen a found jump without trading it for a better average that lands nowhere",
    )
    p.add_argument(
        "--no-check",
        action="store_true",
        help="skip the check of each stage's best (a replay in C MuJoCo and --check-episodes "
        "perturbed episodes; on by default, it only measures)",
    )
    p.add_argument(
        "--check-episodes",
        type=int,
        help="perturbed episodes in each stage's check (default 16; 0: the replay only)",
    )
    p.add_argument(
        "--check-height-noise", type=float, help="the check's box height perturbation, +- m (0.01)"
    )
    p.add_argument(
        "--check-friction-noise", type=float, help="the check's relative friction perturbation (0.05)"
    )
    p.add_argument(
        "--check-force-noise", type=float, help="the check's relative force-limit perturbation (0.05)"
    )
    p.add_argument(
        "--check-mass-noise", type=float, help="the check's relative torso mass perturbation (0.05)"
    )
    p.add_argument("--sample", help="states in the utility: knots (default, the paper) or every_step")
    p.add_argument(
        "--init-from",
        metavar="FILE.npz:KEY | RUN_DIR",
        help="start stage 0 at these knots instead of the home pose: an array in an .npz, or a run "
        "folder's last solved curriculum stage (e.g. to go on to taller boxes with --heights)",
    )
    p.add_argument("--skip-curriculum", action="store_true", help="run only the baseline")
    p.add_argument("--skip-baseline", action="store_true", help="run only the curriculum")
    p.add_argument(
        "--continue-on-failure",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="go on after a failed stage (default: stop there, except the quick preset)",
    )
    p.add_argument(
        "--stop-when-solved",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="end a stage at the first checkpoint where its best member succeeds (time to solve); "
        "looked at before the first generation (a warm start that already succeeds runs none) and "
        "then at every checkpoint; without --checkpoint-every, every 10 generations. A look that "
        "scores the best lower than the search's batch did (an MJX outlier) keeps the lower score. "
        "On in the fast preset; --no-stop-when-solved runs every stage its whole --generations",
    )
    p.add_argument(
        "--replay-gate",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="count a stage (and the baseline) as solved only if its best also succeeds replayed in "
        "C MuJoCo (float64): an MJX run moves on only from jumps that MuJoCo's viewer shows "
        "succeeding. One C rollout per look whose best succeeds; no effect on the native backend "
        "unless --replay-iterations sets another solver cap. "
        "Refusals are counted in metrics.json (replay_refusals). Off by default",
    )
    p.add_argument(
        "--replay-iterations",
        type=int,
        help="Newton iteration cap of C MuJoCo in the C replays (the check's and --replay-gate's); "
        "default: the run's own C solver cap (--solver-iterations, else --native-iterations). "
        "With --replay-gate it also gates a native run",
    )
    p.add_argument(
        "--native-iterations",
        type=int,
        help="Newton iteration cap of C MuJoCo, where --solver-iterations is not given: the native "
        "backend's physics and the C replays (default 20: converged on the Laikago's box contacts, "
        "where the scene's 4 are not; docs/RESULTS.md). MJX keeps the scene's 4, close to converged there",
    )
    p.add_argument(
        "--solver-iterations",
        type=int,
        help="Newton iteration cap of the search's own physics, either backend (default: the "
        "scene's 4 on MJX, --native-iterations on the native backend)",
    )
    p.add_argument(
        "--restart-patience",
        type=int,
        help="restart the search at the stage's best member after this many generations without "
        "improvement (step size back to --restart-sigma, fresh covariance); the budget is unchanged; "
        "0 is off (the default, except the Laikago's fast preset: 50)",
    )
    p.add_argument("--restart-sigma", type=float, help="step size of a restart (default --sigma)")
    p.add_argument(
        "--restart-from",
        choices=("best", "start"),
        help="where a restart puts the search: the stage's best member (best, the default except "
        "the Laikago's fast preset) or the stage's own start, a fresh attempt each time that leaves "
        "a local optimum such as lying on the box (start; patience then counts from the attempt's "
        "own best)",
    )
    p.add_argument(
        "--restart-tol",
        type=float,
        help="how much the best must rise for the patience to start again (utility units; default 0, "
        "any rise, except the Laikago's fast preset: 1): a search creeping up a local optimum is "
        "restarted too",
    )
    p.add_argument(
        "--retime",
        type=int,
        help="start each stage at the best of its warm start and the warm start run 1 to RETIME knot "
        "intervals earlier or later, evaluated in one batch (0 is off: the default, except the "
        "Laikago's fast preset: 5; docs/fitness.md)",
    )
    p.add_argument(
        "--retime-failed",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="with --retime, a stage whose best fails retimes that best the same way before it is "
        "scored (one batch; a succeeding retiming replaces it): on by default in the Laikago's fast "
        "preset only",
    )
    p.add_argument(
        "--split-failed",
        type=int,
        help="split a failed step up to this many times in all: a stage halfway between the last "
        "solved box and the failed one is inserted, then the failed box is tried again from its best; "
        "each gets the stage's generations and the baseline's budget grows to match (0, the default, "
        "is off, except the Laikago's fast preset: 6)",
    )
    p.add_argument(
        "--split-min-step",
        type=float,
        help="with --split-failed, split a failed step only while the inserted box would be at least "
        "this many metres above the last solved one (0, the default: down to a millimetre; the "
        "Laikago's fast preset: 0.0125)",
    )
    p.add_argument(
        "--backtrack",
        type=int,
        help="when a failed step is not recovered (by a polish or a split), back up this many times in "
        "all instead of ending: the last box whose jump a search found is solved again from that "
        "stage's start by a fresh search, the boxes solved since again from the new jump, then the "
        "failed box is retried; a redo that fails goes one jump further back (0, the default, is "
        "off). With --resume it may be raised: a run that ended on a failure then goes on",
    )
    p.add_argument(
        "--polish-failed",
        type=int,
        help="when a stage fails after a solved one, first polish the solved stage's best (a short "
        "search, population 64, at the solved box, for a jump that also lands on boxes within 12.5 mm "
        "while it still lands on the solved one) and try the failed box again from it, before any "
        "split; at most this many polishes a run, one per solved stage (0, the default, is off)",
    )
    p.add_argument(
        "--polish-generations", type=int, help="with --polish-failed, generations of each polish (80)"
    )
    p.add_argument(
        "--polish-population", type=int, help="with --polish-failed, each polish's population (64)"
    )
    p.add_argument(
        "--refine-steps",
        type=int,
        help="after each stage's CMA-ES, refine its best by this many gradient steps through MJX "
        "(optax); kept only if it scores higher (off by default)",
    )
    p.add_argument("--refine-lr", type=float, help="refinement learning rate, knot units (0.01)")
    p.add_argument("--refine-optimizer", help="adam (default) or sgd")
    p.add_argument(
        "--refine-mode",
        help="reverse (default: one-iteration surrogate, one backward pass) or forward (exact "
        "gradient of the MJX utility, one tangent rollout per parameter)",
    )
    p.add_argument(
        "--refine-smoothness",
        type=float,
        help="weight of the squared differences of consecutive knots in the refined objective (0)",
    )
    p.add_argument(
        "--refine-window", type=int, help="cut the gradient every this many control steps (whole episode)"
    )
    p.add_argument("--refine-clip", type=float, help="clip the gradient's global norm to this (1.0)")
    p.add_argument("--no-video", action="store_true", help="skip the GIFs and filmstrips")
    p.add_argument(
        "--max-body-contact",
        type=float,
        help="the success test also asks that the torso (not the legs) touch the box for at most this "
        "many seconds in all; e.g. 0.1 tells a jump from a crawl over the box (default: not tested, "
        "except the Laikago's fast preset: 0.1; inf turns it off)",
    )
    p.add_argument(
        "--end-off-box",
        action="store_true",
        help="the success test also asks that no part of the robot touch the box in the last state: "
        "all four feet off it, not stretched from its top to the floor beyond (default: not tested)",
    )
    p.add_argument(
        "--action-map",
        choices=("mirrored", "independent"),
        help="what the search's action drives: 'mirrored' (the default, the paper's: the Laikago's left "
        "and right legs take one 6-D action, the hip's sign flipped) or 'independent' (one action "
        "dimension per actuator: 12 for the Laikago, 240 parameters at N = 20; the cheetah's map is "
        "that already). --init-from knots of the mirrored map are carried over exactly. A resumed run "
        "keeps its folder's map",
    )
    p.add_argument("--duration", type=float, help=argparse.SUPPRESS)  # tests only: shorter episodes
    p.add_argument("--out", type=Path, help="run folder (default runs/<task>-<timestamp>/)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoints")
    p.add_argument(
        "--compile-cache",
        type=Path,
        metavar="DIR",
        help="keep the compiled XLA programs in DIR (jax's persistent compilation cache): a resumed or "
        "repeated run of the same shapes on the same machine loads them instead of compiling; on one "
        "H200, resuming a Laikago MJX run inside a stage compiled for 2.6 s from it against 26 s "
        "without. On a CPU jax stores no program with a host callback, so the native backend's "
        "search compiles each time (default: the folder in JAX_COMPILATION_CACHE_DIR if set, else none)",
    )
    p.add_argument(
        "--status",
        action="store_true",
        help="print what --out's checkpoints say (stages finished, the stage in flight, its generation and "
        "best utility, time spent, the most its remaining budget takes at the run's pace) and exit; "
        "reads only, so it is safe beside the running process",
    )
    return p
