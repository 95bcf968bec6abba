"""What the experiments show on the terminal and how they answer Ctrl-C.

A progress bar (tqdm on a terminal, plain lines otherwise), the two-step stop:
the first SIGINT or SIGTERM asks the search to stop at its next checkpoint, a
second stops at once (both answered at once, even while XLA runs a chunk; a
repeat within half a second is the same stop), and MuJoCo's log sent to the run
folder instead of the terminal.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import sys
import threading
import time

__all__ = [
    "REPEAT_WINDOW_S",
    "ProgressBar",
    "Stopper",
    "count_warnings",
    "install_stopper",
    "mujoco_log_to",
    "report_mujoco_log",
]


class ProgressBar:
    """A tqdm bar per stage on a terminal; plain lines every 10% otherwise."""

    def __init__(self, steps_per_generation: int):
        self.steps = steps_per_generation
        self.tty = sys.stderr.isatty()
        self.bar = None
        self.key = None
        self.t0 = time.perf_counter()
        self.gen0 = 0

    def __call__(self, p):
        key = (p.run, p.stage)
        if key != self.key:
            self.close()
            # Rates count from the first report seen (a resumed stage starts part-way; the first
            # generation's own time is unknown), so the first report has none.
            self.key, self.t0, self.gen0 = key, time.perf_counter(), p.generation
            if self.tty:
                from tqdm import tqdm

                self.bar = tqdm(
                    total=p.generations,
                    initial=p.generation - 1,
                    desc=f"{p.run} stage {p.stage}",
                    leave=True,
                    file=sys.stderr,
                )
        elapsed, done = time.perf_counter() - self.t0, p.generation - self.gen0
        rate = f"{self.steps * done / elapsed:.3g}" if done > 0 and elapsed > 0 else "-"
        eta = f"{elapsed / done * (p.generations - p.generation):.0f}s" if done > 0 else "-"
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(best=f"{p.best_so_far:.2f}", solved=p.solved_stages, steps_s=rate)
        elif p.generation == p.generations or p.generation % max(1, p.generations // 10) == 0:
            print(
                f"[{p.run} stage {p.stage}] gen {p.generation}/{p.generations} best {p.best_so_far:.3f} "
                f"solved {p.solved_stages} {rate} env-steps/s eta {eta}",
                file=sys.stderr,
                flush=True,
            )

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


# A signal that comes again within this long after the first is the same request. coreutils
# `timeout` (without --foreground) sends its signal to the command and then to the command's
# process group, so the command may get it twice, microseconds apart; a person who reads "Ctrl-C
# again to stop now" and presses it takes longer than this.
REPEAT_WINDOW_S = 0.5


class Stopper:
    """Ctrl-C or SIGTERM (a scheduler's or ``timeout``'s stop) during the search.

    The first asks the search to stop at its next checkpoint (``request_stop``), so the
    chunk that is running is finished and saved and no exception breaks off XLA; a
    second stops at once (``stop_now``), keeping the last checkpoint. A second that comes
    within ``repeat_s`` of the first is taken for the same signal delivered twice (as
    ``timeout`` does) and ignored.

    Args:
      request_stop: called with no argument on the first signal.
      stop_now: called on the second; it should not return (:func:`install_stopper`'s
        ends the process). Default: raise ``KeyboardInterrupt``, as Python's Ctrl-C does.
      repeat_s: how long after the first a signal is still the same request, s.
      clock: seconds, monotonic (``time.monotonic``).
    """

    def __init__(self, request_stop, stop_now=None, repeat_s: float = REPEAT_WINDOW_S, clock=time.monotonic):
        self.request_stop = request_stop
        self.stop_now = stop_now
        self.repeat_s = repeat_s
        self.clock = clock
        self.count = 0
        self.first_at = None

    def __call__(self, signum, frame=None):
        now = self.clock()
        if self.first_at is not None and now - self.first_at < self.repeat_s:
            return
        self.count += 1
        if self.count > 1:
            if self.stop_now is None:
                raise KeyboardInterrupt
            self.stop_now()
            return
        self.first_at = now
        self.request_stop()
        # os.write, not print: the handler may interrupt a print to the same stream.
        os.write(2, b"\nstopping at the next checkpoint (Ctrl-C again to stop now)\n")


def _exit_now(farewell: str):
    def stop_now():
        for stream in (sys.stdout, sys.stderr):  # what was printed before, e.g. to a file
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os.write(
            2, f"\nstopped now: the generations since the last checkpoint are lost. {farewell}\n".encode()
        )
        os._exit(130)  # the main thread may be inside XLA for minutes; no exception reaches it there

    return stop_now


def install_stopper(request_stop, farewell: str = "", stop_now=None):
    """Route SIGINT and SIGTERM to a :class:`Stopper`; returns it and the undo.

    Python runs signal handlers in the main thread only once it is back in Python code,
    and during a search chunk it waits inside XLA (a chunk of many generations can take
    minutes). So the handlers here do nothing: the signal's number goes through
    ``signal.set_wakeup_fd`` to a watcher thread, which answers at once: the first signal
    asks to stop at the next checkpoint (and says so), the second (half a second or
    more later) prints ``farewell`` and ends the process with code 130. Checkpoints are
    renamed into place when complete, so an exit at any moment keeps the last one.

    Args:
      request_stop: :func:`mjx_curriculum.request_stop`.
      farewell: the line printed on a stop at once, e.g. the command that resumes.
      stop_now: what the second signal does instead (called from the watcher thread).
    """
    if threading.current_thread() is not threading.main_thread():
        # Signal handlers can only be set from the main thread.
        return Stopper(request_stop), lambda: None
    stopper = Stopper(request_stop, stop_now or _exit_now(farewell))
    reader, writer = socket.socketpair()
    writer.setblocking(False)
    previous = {sig: signal.signal(sig, _ignore) for sig in (signal.SIGINT, signal.SIGTERM)}
    previous_fd = signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)

    def watch():
        while data := reader.recv(64):  # empty once the undo closes the writer
            for signum in data:
                if signum in previous:
                    stopper(signum)

    watcher = threading.Thread(target=watch, name="stopper", daemon=True)
    watcher.start()

    def restore():
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        signal.set_wakeup_fd(previous_fd)
        writer.close()
        watcher.join(timeout=5)
        reader.close()
        request_stop(False)  # a request that came after the last run's last check

    return stopper, restore


def _ignore(signum, frame):
    """The Python-level handler: the watcher thread of :func:`install_stopper` acts instead."""


@contextlib.contextmanager
def mujoco_log_to(path):
    """Send MuJoCo's log to the file ``path`` (appended) instead of the console, for the block.

    A search samples members whose simulation diverges (they rank last); C MuJoCo warns once
    for each, from every rollout thread, which would bury the progress bar.
    """
    import mujoco

    before = mujoco.MjLogConfig.get()
    config = mujoco.MjLogConfig.get()
    config.logto_console = False
    config.logto_file = True
    config.logfile = str(path)
    mujoco.MjLogConfig.set(config)
    try:
        yield
    finally:
        mujoco.MjLogConfig.set(before)


def count_warnings(path) -> int:
    """How many warnings MuJoCo wrote to the log file ``path`` (0 when there is none)."""
    try:
        with open(path, errors="replace") as f:
            return sum(line.startswith("WARNING") for line in f)
    except FileNotFoundError:
        return 0


def report_mujoco_log(path) -> None:
    """One line on stderr saying how many warnings MuJoCo wrote to ``path``; nothing when none."""
    n = count_warnings(path)
    if n:
        print(
            f"MuJoCo logged {n} warnings to {path} (members whose simulation diverged; they rank last)",
            file=sys.stderr,
        )
