"""Radial-basis-function action trajectories (the paper's parameterisation).

An action trajectory ``u(t)`` on ``[0, T]`` is described by ``N`` target points
("knots") ``u_1 .. u_N`` at the evenly spread times ``t_i = linspace(0, T, N)``,
so the first knot sits at ``t = 0`` and the last at ``t = T``. Between them
``u(t) = sum_i w_i phi(|t - t_i|)`` with the multiquadric kernel
``phi(r) = sqrt((r / eps)^2 + 1)`` and ``eps = T / N`` by default. The weights
solve the square linear system ``Phi w = u`` (the least-squares solution of the
paper, exact because the kernel matrix is non-singular), so ``u(t_i) = u_i``.

Because ``w`` is linear in the knots, the whole map from knots to the controls
at every control step is one matrix ``A`` of shape ``(num_steps, N)``:
``controls = A @ knots``. :class:`RBFBasis` holds ``A``; :func:`decode` applies it
to any batch of knots with one matmul. Nothing here knows about MuJoCo.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "RBFBasis",
    "decode",
    "interpolation_matrix",
    "knot_times",
    "make_basis",
    "multiquadric",
]


def knot_times(num_points: int, duration: float) -> np.ndarray:
    """Times of the ``num_points`` knots: ``linspace(0, duration, num_points)``, seconds."""
    _check_points_and_duration(num_points, duration)
    return np.linspace(0.0, duration, num_points)


def multiquadric(r: jax.Array, epsilon: float | jax.Array) -> jax.Array:
    """The multiquadric kernel ``sqrt((r / eps)^2 + 1)``."""
    return jnp.sqrt(jnp.square(r / epsilon) + 1.0)


def interpolation_matrix(
    knot_times: jax.Array, query_times: jax.Array, epsilon: float | jax.Array
) -> jax.Array:
    """The linear map from knot values to values at ``query_times``.

    Args:
      knot_times: ``(N,)`` times of the target points, seconds, distinct.
      query_times: ``(Q,)`` times at which to evaluate ``u``, seconds.
      epsilon: kernel width, seconds, > 0.

    Returns:
      ``A`` of shape ``(Q, N)``, float32, with ``u(query_times) = A @ u_knots``.

    Precision: with concrete inputs (the usual case: the matrix is constant data)
    the kernel system is solved in float64 on the host and the result rounded to
    float32, which keeps ``A`` exact at the knots for any N tried (up to 1000).
    With traced inputs (inside ``jit``) it is solved in the inputs' dtype; in
    float32 that is accurate to 1e-5 at the knots only up to N = 10 at
    ``eps = T / N`` (the kernel matrix's condition number grows like N^2;
    see ``docs/rbf.md``).
    """
    traced = any(isinstance(x, jax.core.Tracer) for x in (knot_times, query_times, epsilon))
    xp = jnp if traced else np
    knots = xp.asarray(knot_times) if traced else np.asarray(knot_times, np.float64)
    queries = xp.asarray(query_times) if traced else np.asarray(query_times, np.float64)
    if knots.ndim != 1 or queries.ndim != 1:
        raise ValueError(
            f"knot_times and query_times must be 1-D, got shapes {knots.shape} and {queries.shape}"
        )
    if knots.shape[0] < 2:
        raise ValueError(f"need at least 2 knots, got {knots.shape[0]}")
    if not traced and not float(epsilon) > 0:
        raise ValueError(f"epsilon must be > 0, got {epsilon}")
    kernel = xp.sqrt(xp.square(xp.abs(knots[:, None] - knots[None, :]) / epsilon) + 1.0)
    query = xp.sqrt(xp.square(xp.abs(queries[:, None] - knots[None, :]) / epsilon) + 1.0)
    # Phi is symmetric, so A = query @ Phi^-1 = solve(Phi, query^T)^T.
    matrix = xp.linalg.solve(kernel, query.T).T
    return jnp.asarray(matrix, dtype=jnp.float32) if not traced else matrix


@dataclasses.dataclass(frozen=True, eq=False)
class RBFBasis:
    """Everything needed to turn knots into per-step controls.

    Attributes:
      num_points: N, number of knots.
      duration: T, episode length, seconds.
      control_dt: seconds between control steps.
      epsilon: kernel width, seconds.
      matrix: ``(num_steps, N)`` float32; row ``k`` gives the control applied
        during step ``k``, i.e. at time ``k * control_dt``.
    """

    num_points: int
    duration: float
    control_dt: float
    epsilon: float
    matrix: jax.Array

    @property
    def num_steps(self) -> int:
        """Control steps in one episode: ``round(T / control_dt)``."""
        return int(self.matrix.shape[0])

    @property
    def knot_times(self) -> np.ndarray:
        """``(N,)`` knot times, seconds."""
        return knot_times(self.num_points, self.duration)

    @property
    def knot_steps(self) -> np.ndarray:
        """``(N,)`` index of the state nearest each knot time.

        State 0 is the initial state, state ``k`` the one after ``k`` control
        steps (time ``k * control_dt``).
        """
        return np.rint(self.knot_times / self.control_dt).astype(np.int32)


def make_basis(
    num_points: int,
    duration: float,
    control_dt: float,
    epsilon: float | None = None,
) -> RBFBasis:
    """Build the basis for ``num_points`` knots over ``[0, duration]``.

    The matrix is built once in float64 on the host (it is constant data) and
    stored in float32 (see :func:`interpolation_matrix`).

    Args:
      num_points: N >= 2.
      duration: T > 0, seconds.
      control_dt: 0 < control_dt <= T, seconds.
      epsilon: kernel width, seconds; default ``T / N`` (the paper's heuristic).
    """
    _check_points_and_duration(num_points, duration)
    if not control_dt > 0 or control_dt > duration:
        raise ValueError(f"control_dt must be in (0, duration={duration}], got {control_dt}")
    if epsilon is None:
        epsilon = duration / num_points
    if not epsilon > 0:
        raise ValueError(f"epsilon must be > 0, got {epsilon}")
    num_steps = round(duration / control_dt)
    matrix = interpolation_matrix(
        knot_times(num_points, duration), np.arange(num_steps) * control_dt, epsilon
    )
    return RBFBasis(
        num_points=int(num_points),
        duration=float(duration),
        control_dt=float(control_dt),
        epsilon=float(epsilon),
        matrix=matrix,
    )


def decode(basis: RBFBasis, knots: jax.Array) -> jax.Array:
    """Controls at every control step from knots.

    Args:
      basis: from :func:`make_basis`.
      knots: ``(..., N, action_dim)``, any leading batch dims (e.g. population).

    Returns:
      ``(..., num_steps, action_dim)``, same units as the knots.
    """
    knots = jnp.asarray(knots)
    if knots.ndim < 2 or knots.shape[-2] != basis.num_points:
        raise ValueError(f"knots must have shape (..., {basis.num_points}, action_dim), got {knots.shape}")
    if not jnp.issubdtype(knots.dtype, jnp.floating):
        raise ValueError(f"knots must be floating point, got dtype {knots.dtype}")
    matrix = basis.matrix.astype(knots.dtype)
    # Full float32 products: a GPU's default (TF32 on an H100) rounds the knots to 10 mantissa bits,
    # control errors of order 1e-3 rad (an estimate), enough to end a chaotic jump elsewhere.
    return jnp.einsum("sn,...na->...sa", matrix, knots, precision=jax.lax.Precision.HIGHEST)


def _check_points_and_duration(num_points: int, duration: float) -> None:
    if not isinstance(num_points, (int, np.integer)) or num_points < 2:
        raise ValueError(f"num_points must be an integer >= 2, got {num_points!r}")
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a finite number > 0, got {duration!r}")
