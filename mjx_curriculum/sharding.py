"""Spreading the population over devices with ``jax.sharding``.

The population axis of the knots is sharded over a 1-D (or larger) device mesh
axis named ``"pop"``; everything per member (decode, rollout, utility) then
runs where its member lives, and the strategy state, which is small, stays
replicated. A population that does not divide by the number of devices is
padded with copies of the zero knots and the padding is dropped from every
output, so any population works on any device count.

Several hosts: call ``jax.distributed.initialize()`` in every process before
anything else; ``population_mesh()`` then spans every process's devices
(``jax.devices()``), and each process runs the same program (see
``docs/scaling.md``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["POP_AXIS", "pad_population", "population_mesh", "replicate", "shard_population"]

POP_AXIS = "pop"


def population_mesh(devices=None) -> Mesh:
    """A 1-D mesh named ``"pop"`` over ``devices`` (default: every device of every process)."""
    devices = jax.devices() if devices is None else list(devices)
    if not devices:
        raise ValueError("population_mesh needs at least one device")
    return Mesh(np.asarray(devices), (POP_AXIS,))


def check_mesh(mesh: Mesh) -> Mesh:
    if not isinstance(mesh, Mesh):
        raise ValueError(f"mesh must be a jax.sharding.Mesh, got {type(mesh).__name__}")
    if POP_AXIS not in mesh.axis_names:
        raise ValueError(f"mesh needs an axis named {POP_AXIS!r}; it has {mesh.axis_names}")
    return mesh


def pad_population(x: jax.Array, multiple: int) -> tuple[jax.Array, int]:
    """``x`` with zero rows appended to a multiple of ``multiple``, and the original length."""
    pop = x.shape[0]
    extra = -pop % multiple
    if extra:
        x = jnp.concatenate([x, jnp.zeros((extra, *x.shape[1:]), x.dtype)], axis=0)
    return x, pop


def shard_population(x: jax.Array, mesh: Mesh) -> jax.Array:
    """Constrain the leading (population) axis of ``x`` to the mesh's ``"pop"`` axis."""
    spec = PartitionSpec(POP_AXIS, *([None] * (x.ndim - 1)))
    return jax.lax.with_sharding_constraint(x, NamedSharding(mesh, spec))


def replicate(x: jax.Array, mesh: Mesh | None) -> jax.Array:
    """Constrain ``x`` to be replicated on every device of ``mesh`` (a no-op without a mesh).

    The strategy update runs replicated: sharding its reductions would change their
    summation order, and CMA-ES's eigendecomposition of a near-isotropic covariance
    turns such rounding differences into a different (equally valid) sample basis.
    """
    if mesh is None:
        return x
    return jax.lax.with_sharding_constraint(x, NamedSharding(mesh, PartitionSpec()))
