"""The batch's processes end with it, whatever ends it (issue #28).

A ProcessPoolExecutor's forkserver workers outlived a killed batch by as long as one
cared to wait: each worker holds the write end of its own call queue and of the
forkserver's liveness pipe, so nothing either waits on ever ends, and the drive in
flight went on writing into --out. Here:

- the forkserver (its preload list imports gradientd.fleet.forkserver_preload) asks the
  kernel to SIGKILL it when the batch dies (prctl PR_SET_PDEATHSIG);
- each worker (the pool's initializer, `worker_init`) asks the same for when its parent,
  the forkserver, dies, ignores SIGINT (a Ctrl-C is the batch's to handle, not a
  traceback per worker), and watches the batch's process through a pidfd: the moment the
  batch is gone the worker ends (os._exit), even if the forkserver lingers;
- on SIGTERM, SIGINT or SIGHUP the batch kills its workers itself (LocalPool.run).
"""

from __future__ import annotations

import ctypes
import os
import select
import signal
import threading
import time

PR_SET_PDEATHSIG = 1  # linux/prctl.h
ORPHANED_EXIT = 70  # EX_SOFTWARE: a worker whose batch is gone (nobody reads it)
POLL_S = 0.2  # where there is no pidfd (Linux < 5.3): how often the batch is looked for


def die_with_parent(sig: int = signal.SIGKILL) -> bool:
    """Ask the kernel to send `sig` to this process when its parent dies (Linux)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def watch_process(pid: int) -> None:
    """End this process (os._exit) as soon as process `pid` has exited (a daemon thread)."""
    try:
        fd: int | None = os.pidfd_open(pid)
    except ProcessLookupError:
        os._exit(ORPHANED_EXIT)  # gone already
    except (OSError, AttributeError):
        fd = None

    def wait() -> None:
        if fd is not None:
            select.select([fd], [], [])  # readable when the process has exited
        else:
            while _alive(pid):
                time.sleep(POLL_S)
        os._exit(ORPHANED_EXIT)

    threading.Thread(target=wait, name="gradientd-lifeline", daemon=True).start()


def worker_init(batch_pid: int) -> None:
    """A pool worker's initializer: dies with the forkserver and with the batch."""
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch_process(batch_pid)
