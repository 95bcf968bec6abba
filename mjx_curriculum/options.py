"""The fitness options: how the utility is computed and how each member is scored.

:class:`FitnessOptions` is a frozen, validated dataclass: the utility's weights
and penalties, where states are sampled, the physics solver overrides, the
robust score over perturbed episodes and the MJX implementation. It is data only;
:func:`mjx_curriculum.make_fitness` turns it into a function.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from mjx_curriculum import robust

__all__ = ["BACKENDS", "MJX_IMPLS", "NATIVE_ITERATIONS", "FitnessOptions"]

BACKENDS = ("auto", "mjx", "native")
MJX_IMPLS = ("jax", "warp")

# C MuJoCo's Newton cap on the native backend and in C replays. The scenes' 4 suit MJX, which
# is close to converged there; C MuJoCo at 4 is not converged on the Laikago's box contacts
# and ends found jumps elsewhere, where 6 or more agree and 20 matches 100 to the printed digit
# (docs/RESULTS.md). Newton stops at its tolerance first, so the cap costs nothing measurable.
NATIVE_ITERATIONS = 20


@dataclasses.dataclass(frozen=True)
class FitnessOptions:
    """How the utility is computed.

    Attributes:
      sample: ``"knots"`` (default, the paper: the state at each of the N knot
        times, nearest control step) or ``"every_step"`` (every control step).
      position_weight: weight of the torso position error.
      orientation_weight: weight of the orientation error.
      joint_weight: weight of the joint-angle error. All weights default to 1:
        the plain norm of the paper's state error.
      final_weight: extra weight of the final state's error, in units of one
        sampled state (default 0: the paper's plain sum). It pulls the end of
        the motion toward the goal, which the plain sum of 21 states barely does.
      settle_weight: extra weight spread evenly over the states of the task's
        end window (``task.settle_time``), in units of one sampled state in
        all (default 0). It rewards being at the goal for the whole window, as
        the success test asks, where ``final_weight`` rewards one instant.
      tilt_penalty: subtracted from the utility times how far the torso's lowest
        uprightness (cos of its tilt, checked every control step) fell below
        ``cos(task.max_tilt)``: 1 x the penalty for a full somersault. Default 0.
        The success test fails such motions; with the paper's sum they can
        still score well (docs/RESULTS.md).
      speed_penalty: subtracted from the utility times how far the torso's
        largest speed over the end window exceeds ``task.settle_speed``, per
        m/s. Default 0. The success test asks for a slow torso there; the
        state error alone can score a motion that passes through the goal at
        speed above one that stands at it (docs/RESULTS.md). The speed is read
        from the rollout without a gradient.
      contact_penalty: subtracted from the utility per second that the
        torso body's geoms (``task.body_geoms``: the Laikago's trunk, the
        cheetah's torso and head) touch the box (``Metrics.body_contact_time``).
        Default 0. A jump lands on its feet; lying on the box and sliding off it
        is not one (docs/RESULTS.md). Read without a gradient.
      end_box_penalty: subtracted from the utility per metre that the robot's
        nearest part ends closer to the box than ``END_BOX_MARGIN`` (0.05 m) in
        the final state (``Metrics.end_box_gap``; nothing on flat ground).
        Default 0. It tells the search what ``task.end_off_box`` tests: a jump
        that ends stretched from the box top to the floor beyond scores the
        same as one that ends clear of it otherwise. Read without a gradient.
      max_qvel: a rollout with any |qvel| above this (m/s or rad/s) is diverged.
      iterations: override the model's constraint-solver iterations (both
        backends). ``jax.grad`` through MJX needs ``iterations=1``: MJX's solver
        loop is a ``while_loop`` otherwise, which reverse mode cannot differentiate.
      native_iterations: C MuJoCo's Newton iteration cap where ``iterations``
        is unset: on the native backend and in the C replays of
        ``mjx_curriculum.check`` and the replay gate. Default
        ``NATIVE_ITERATIONS`` (20, converged on the box contacts); None keeps
        the scene's (4), what run folders written before this option used. MJX
        always keeps the scene's.
      ls_iterations: override the model's line-search iterations.
      unroll: physics steps per iteration of the MJX time scan (``lax.scan``'s
        ``unroll``; with Warp, states scored per iteration of the scan over each
        chunk); changes speed only, never the result's values beyond float
        rounding.
      episodes: R, perturbed episodes per member (``mjx_curriculum.robust``);
        1 with no noise is the paper's single nominal episode.
      height_noise: box height perturbation, m (uniform in +-this).
      friction_noise: relative friction perturbation (uniform in +-this, < 1).
      force_noise: relative actuator force-limit perturbation (uniform in +-this, < 1).
      mass_noise: relative torso mass (and inertia) perturbation (uniform in +-this, < 1).
      robust_score: ``"mean"`` or ``"quantile"`` of a member's R utilities.
      robust_quantile: the quantile for ``robust_score="quantile"``, in [0, 1]
        (0 is the worst episode).
      robust_gate: also roll out the nominal episode and rank every member that
        fails its test below every member that passes it
        (``mjx_curriculum.robust.gate``): a robust search that keeps a found jump
        while it widens it. Needs perturbed episodes.
      gradient_window: MJX: cut the gradient through the physics state every
        this many control steps (truncated backpropagation through time, for
        ``jax.grad`` over long contact-rich episodes); values are unchanged.
        Default none (the whole episode). See ``mjx_curriculum.refine``.
      mjx_impl: which implementation runs the MJX backend: ``"jax"`` (default,
        MJX's XLA physics; differentiable, shardable over devices) or ``"warp"``
        (MuJoCo Warp's CUDA kernels; on one device, no gradient; needs
        ``warp-lang``: the ``warp`` extra). Warp's contact buffer is sized for
        the population times ``episodes``: put every rollout on the population
        axis rather than in a ``vmap`` of your own around the fitness, or Warp
        reports a contact overflow. The native backend ignores it.
      warp_chunk: Warp: control steps per call into Warp's kernels (the largest
        divisor of the episode's steps up to this). Each call stages every
        buffer of a step (about half a millisecond at 4096 worlds, most of it
        whatever the population), then replays one CUDA graph for all its steps. Changes speed only: the
        states are the same bits for any value on the CPU (tests/test_warp.py);
        on a GPU, whose Warp kernels are not bitwise repeatable from one call to
        the next, the same to float32 rounding.
    """

    sample: Literal["knots", "every_step"] = "knots"
    position_weight: float = 1.0
    orientation_weight: float = 1.0
    joint_weight: float = 1.0
    final_weight: float = 0.0
    settle_weight: float = 0.0
    tilt_penalty: float = 0.0
    speed_penalty: float = 0.0
    contact_penalty: float = 0.0
    end_box_penalty: float = 0.0
    max_qvel: float = 200.0
    iterations: int | None = None
    native_iterations: int | None = NATIVE_ITERATIONS
    ls_iterations: int | None = None
    unroll: int = 1
    episodes: int = 1
    height_noise: float = 0.0
    friction_noise: float = 0.0
    force_noise: float = 0.0
    mass_noise: float = 0.0
    robust_score: Literal["mean", "quantile"] = "mean"
    robust_quantile: float = 0.25
    robust_gate: bool = False
    gradient_window: int | None = None
    mjx_impl: Literal["jax", "warp"] = "jax"
    warp_chunk: int = 50

    def __post_init__(self):
        if self.sample not in ("knots", "every_step"):
            raise ValueError(f"sample must be 'knots' or 'every_step', got {self.sample!r}")
        for name in (
            "position_weight",
            "orientation_weight",
            "joint_weight",
            "final_weight",
            "settle_weight",
            "tilt_penalty",
            "speed_penalty",
            "contact_penalty",
            "end_box_penalty",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if not self.max_qvel > 0:
            raise ValueError(f"max_qvel must be > 0, got {self.max_qvel}")
        for name in ("iterations", "native_iterations", "ls_iterations"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
                raise ValueError(f"{name} must be an integer >= 1 or None, got {value!r}")
        if not isinstance(self.unroll, int) or self.unroll < 1:
            raise ValueError(f"unroll must be an integer >= 1, got {self.unroll!r}")
        if not isinstance(self.episodes, int) or self.episodes < 1:
            raise ValueError(f"episodes must be an integer >= 1, got {self.episodes!r}")
        robust.validate_noise(self)
        if self.robust_score not in robust.SCORES:
            raise ValueError(f"robust_score must be one of {robust.SCORES}, got {self.robust_score!r}")
        if not (np.isfinite(self.robust_quantile) and 0 <= self.robust_quantile <= 1):
            raise ValueError(f"robust_quantile must be in [0, 1], got {self.robust_quantile}")
        if not isinstance(self.robust_gate, bool):
            raise ValueError(f"robust_gate must be True or False, got {self.robust_gate!r}")
        if self.robust_gate and robust.is_nominal(self):
            raise ValueError("robust_gate needs perturbed episodes (episodes > 1 or a noise scale > 0)")
        if self.gradient_window is not None and (
            not isinstance(self.gradient_window, int) or self.gradient_window < 1
        ):
            raise ValueError(f"gradient_window must be an integer >= 1 or None, got {self.gradient_window!r}")
        if self.mjx_impl not in MJX_IMPLS:
            raise ValueError(f"mjx_impl must be one of {MJX_IMPLS}, got {self.mjx_impl!r}")
        if not isinstance(self.warp_chunk, int) or self.warp_chunk < 1:
            raise ValueError(f"warp_chunk must be an integer >= 1, got {self.warp_chunk!r}")
        if self.mjx_impl == "warp" and self.gradient_window is not None:
            raise ValueError("mjx_impl='warp' has no gradient: gradient_window needs mjx_impl='jax'")
