"""``mujoco.mjx``, imported without its notice about the optional Warp implementation.

MJX prints "Failed to import warp: ..." (and the same for mujoco_warp) to stdout when it is
imported without the ``warp-lang`` package. Warp is optional here (``FitnessOptions.mjx_impl``,
``mjx_curriculum._warp`` says when it is missing), so on every command's first lines that notice is
noise; anything else MJX prints is passed on.
"""

import contextlib
import io
import sys

_NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")

with contextlib.redirect_stdout(io.StringIO()) as _out:
    from mujoco import mjx

for _line in _out.getvalue().splitlines():
    if _line and not _line.startswith(_NOTICES):
        print(_line, file=sys.stdout)

__all__ = ["mjx"]
