"""Orbax checkpoints of a running search, tied to the config that made them.

A checkpoint is one orbax step folder holding the search carry (PRNG key,
strategy state, best member; a pytree of arrays) and a JSON "progress" record
(stage, generation, finished stages' results, the config fingerprint). Orbax
writes each step to a temporary folder and renames it when complete, so a
process killed at any moment leaves the previous checkpoint intact.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

__all__ = ["CheckpointMismatchError", "Checkpointer", "fingerprint", "read_checkpoint", "read_progress"]


class CheckpointMismatchError(ValueError):
    """The checkpoint in a folder was written by a different config."""


def fingerprint(config_dict: dict[str, Any]) -> str:
    """A stable hash of a JSON-serialisable config."""
    text = json.dumps(config_dict, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def read_progress(folder: str | Path) -> tuple[int, dict[str, Any]] | None:
    """The latest checkpoint's step and progress record in ``folder``, read only.

    Safe beside the process that writes the folder: nothing is created or cleaned up, and
    a step still being written is not seen. ``None`` where the folder holds no checkpoint.
    """
    found = _read_latest(folder, carry=False)
    return None if found is None else found[:2]


def read_checkpoint(folder: str | Path) -> tuple[int, dict[str, Any], Any] | None:
    """The latest checkpoint's step, progress record and search carry in ``folder``, read only.

    The carry comes back as saved, without a template (a pytree of arrays: ``best_x`` is the
    stage in flight's best member so far, flat). Safe beside the writing process, as
    :func:`read_progress`; ``None`` where the folder holds no checkpoint.
    """
    return _read_latest(folder, carry=True)


@contextlib.contextmanager
def _quiet_absl():
    """Orbax's absl warnings off (errors still shown) for the block."""
    absl = logging.getLogger("absl")
    level = absl.level
    absl.setLevel(logging.ERROR)
    try:
        yield
    finally:
        absl.setLevel(level)


def _local_template(path: Path) -> Any:
    """The saved tree's shapes and dtypes, placed on this process's first device: a checkpoint
    written on other hardware (a GPU run's, read on a CPU) restores here all the same."""
    with _quiet_absl():  # orbax warns that an item folder has no metadata file of its own
        meta = ocp.StandardCheckpointer().metadata(path)
    meta = getattr(meta, "item_metadata", meta)
    tree = getattr(meta, "tree", meta)
    device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    return jax.tree.map(
        lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=device),
        tree,
        is_leaf=lambda m: hasattr(m, "shape") and hasattr(m, "dtype"),
    )


def _read_latest(folder: str | Path, carry: bool) -> tuple | None:
    folder = Path(folder).absolute()
    if not folder.is_dir():
        return None
    with _quiet_absl():  # orbax warns that a read-only manager neither creates nor saves
        manager = ocp.CheckpointManager(folder, options=ocp.CheckpointManagerOptions(read_only=True))
    try:
        step = manager.latest_step()
        if step is None:
            return None
        items = {"progress": ocp.args.JsonRestore()}
        if carry:
            items["state"] = ocp.args.StandardRestore(_local_template(folder / str(step) / "state"))
        restored = manager.restore(step, args=ocp.args.Composite(**items))
        return (step, restored.progress, restored.state) if carry else (step, restored.progress)
    finally:
        manager.close()


class Checkpointer:
    """Saves and restores ``(carry, progress)`` under ``folder``.

    Args:
      folder: the checkpoint folder (created on first save).
      config_fingerprint: from :func:`fingerprint`; a restore from a folder
        written under another fingerprint raises :class:`CheckpointMismatchError`.
      keep: how many recent checkpoints to keep.
    """

    def __init__(self, folder: str | Path, config_fingerprint: str, keep: int = 2):
        self.folder = Path(folder).absolute()
        self.config_fingerprint = config_fingerprint
        options = ocp.CheckpointManagerOptions(
            max_to_keep=keep, create=True, enable_async_checkpointing=False
        )
        self._manager = ocp.CheckpointManager(self.folder, options=options)

    def latest_step(self) -> int | None:
        return self._manager.latest_step()

    def check_compatible(self) -> None:
        """Raise if the folder holds a checkpoint of another config (nothing is written)."""
        step = self.latest_step()
        if step is None:
            return
        progress = self._manager.restore(
            step, args=ocp.args.Composite(progress=ocp.args.JsonRestore())
        ).progress
        found = progress.get("fingerprint")
        if found != self.config_fingerprint:
            raise CheckpointMismatchError(
                f"checkpoint in {self.folder} was written by a different config "
                f"(fingerprint {found}, this config {self.config_fingerprint}); "
                "use another output folder or the same config"
            )

    def save(self, step: int, carry: Any, progress: dict[str, Any]) -> None:
        progress = dict(progress, fingerprint=self.config_fingerprint)
        self._manager.save(
            step,
            args=ocp.args.Composite(state=ocp.args.StandardSave(carry), progress=ocp.args.JsonSave(progress)),
            force=True,
        )
        self._manager.wait_until_finished()

    def restore(self, template: Any) -> tuple[Any, dict[str, Any]] | None:
        """The latest ``(carry, progress)``, or ``None`` if there is none."""
        step = self.latest_step()
        if step is None:
            return None
        self.check_compatible()
        restored = self._manager.restore(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardRestore(template), progress=ocp.args.JsonRestore()
            ),
        )
        # Uncommitted, as a fresh carry is: jit keys its cache on commitment too, and a committed
        # restored carry would compile the search's generations a second time.
        state = jax.tree.map(lambda v: jnp.asarray(np.asarray(v)), restored.state)
        return state, restored.progress

    def close(self) -> None:
        self._manager.close()
