"""Retimed warm starts: the previous stage's motion, run earlier or later.

A taller box slows a jump down: the warm start from the stage below often
still reaches the goal, but too late to stand there for the success test's
last 0.5 s (seen on the Laikago: its best at 0.40 m lay on the box until 3.2 s
and reached the goal at t = T still moving at 2.3 m/s). CMA-ES, which perturbs
every knot at once, rarely finds the structured change that fixes this: the
same knots, shifted in time. This module lists those shifts, and the curriculum
(``CurriculumConfig.retime``) evaluates them with the warm start in one batch
and starts CMA-ES at the best.

A candidate is a knot sequence ``k`` of N knots changed at one knot index
``i`` by ``L`` knot intervals (``T / N`` each):

- ``advance``: knots ``i .. i+L-1`` are removed, so the motion after them runs
  ``L`` intervals earlier, and the last knot is held for the ``L`` freed
  intervals at the end;
- ``delay``: knot ``i`` is held for ``L`` more intervals, so the motion after it
  runs ``L`` intervals later, and the last ``L`` knots are dropped.

The first knot (the start of the motion) and, for ``advance``, the last knot
(the final pose) are kept. Every candidate is a sequence of the original's
knots, so it stays inside any box that holds them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Shift", "candidates", "num_candidates"]


class Shift(NamedTuple):
    """One retiming: ``direction`` ``"advance"`` or ``"delay"`` by ``length`` knots at knot ``index``."""

    direction: str
    index: int
    length: int

    def to_dict(self) -> dict:
        return {"direction": self.direction, "index": self.index, "length": self.length}


def _shifts(num_points: int, max_shift: int) -> list[Shift]:
    out = []
    for length in range(1, max_shift + 1):
        # advance: remove i .. i+L-1 with 1 <= i and i + L <= N - 1 (first and last knots kept)
        out += [Shift("advance", i, length) for i in range(1, num_points - length)]
        # delay: hold knot i for L more intervals, 1 <= i <= N - L - 1 (the held knot survives)
        out += [Shift("delay", i, length) for i in range(1, num_points - length)]
    return out


def num_candidates(num_points: int, max_shift: int) -> int:
    """How many retimed sequences :func:`candidates` returns (the original not counted)."""
    _validate(num_points, max_shift)
    return len(_shifts(num_points, max_shift))


def _validate(num_points: int, max_shift: int) -> None:
    if not isinstance(num_points, int) or num_points < 2:
        raise ValueError(f"num_points must be an integer >= 2, got {num_points!r}")
    if not isinstance(max_shift, int) or max_shift < 0:
        raise ValueError(f"max_shift must be an integer >= 0, got {max_shift!r}")
    if max_shift > num_points - 2:
        raise ValueError(
            f"max_shift must be at most num_points - 2 = {num_points - 2} (first and last knots kept), "
            f"got {max_shift}"
        )


def candidates(knots: np.ndarray, max_shift: int) -> tuple[np.ndarray, list[Shift]]:
    """Every retiming of ``knots`` by 1 to ``max_shift`` knot intervals.

    Args:
      knots: ``(N, action_dim)``, one member's knots (the task's action units).
      max_shift: the longest shift L, in knot intervals (``T / N`` s each);
        0 gives no candidates.

    Returns:
      ``(stack, shifts)``: ``stack`` ``(C, N, action_dim)`` with the same dtype
      as ``knots``, and ``shifts[c]`` the :class:`Shift` that made ``stack[c]``.
      ``C`` is :func:`num_candidates`; the original is not among them.
    """
    knots = np.asarray(knots)
    if knots.ndim != 2:
        raise ValueError(f"knots must have shape (N, action_dim), got {knots.shape}")
    n = knots.shape[0]
    _validate(n, max_shift)
    shifts = _shifts(n, max_shift)
    out = np.empty((len(shifts), *knots.shape), knots.dtype)
    for c, (direction, i, length) in enumerate(shifts):
        if direction == "advance":
            out[c] = np.concatenate([knots[:i], knots[i + length :], np.repeat(knots[-1:], length, 0)])
        else:
            out[c] = np.concatenate(
                [knots[: i + 1], np.repeat(knots[i : i + 1], length, 0), knots[i + 1 : n - length]]
            )
    return out, shifts
