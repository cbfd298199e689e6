"""Worker processes that never outlive the command that started them.

Every pool of ncsgs (syntheses, certificates, parameter boxes, batches of runs) is made
here.  A worker

* asks Linux to kill it when its parent dies (``PR_SET_PDEATHSIG``), so a command killed
  with SIGKILL takes its workers with it, and exits at once if its parent is already gone;
* ignores Ctrl-C (the parent gets it and terminates the pool).

``WorkerPool`` is a context manager: on a normal exit the workers finish and are joined,
on an exception (Ctrl-C included) they are terminated.  With one worker everything runs in
the calling process, in order.

    with WorkerPool(2, initializer=setup, initargs=(plant,)) as pool:
        for result in pool.map(job, jobs):
            ...
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal

#: prctl option: the signal a process gets when its parent thread dies
PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int | None = None, sig: int = signal.SIGKILL):
    """Have Linux send ``sig`` to this process when its parent dies; exit now if the parent
    (``parent_pid``) is already gone.  Elsewhere than Linux nothing is armed (the pool's
    terminate still ends its workers on a normal or interrupted exit)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    except (OSError, AttributeError):
        return
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)                 # the parent died before prctl took effect


def _start_worker(parent_pid, initializer, initargs):
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:              # pragma: no cover - not Linux
        return os.cpu_count() or 1


class WorkerPool:
    """A pool of ``workers`` processes (default: every core) that die with their parent.

    Parameters
    ----------
    workers : int, optional
        Processes; 1 runs every job in the calling process.
    initializer : callable, optional
        Called once in each worker (in the calling process with one worker) with
        ``initargs``.
    initargs : tuple
    start : {'fork', 'spawn'}
        How workers start: 'fork' inherits the caller's memory (loaded C, models);
        'spawn' starts clean interpreters (no lock a thread of the caller held).
    """

    def __init__(self, workers=None, initializer=None, initargs=(), start="fork"):
        self.workers = max(1, int(workers or cores()))
        self._init, self._args, self._start = initializer, tuple(initargs), start
        self._pool = None

    def __enter__(self):
        if self.workers == 1:
            if self._init is not None:
                self._init(*self._args)
        else:
            ctx = multiprocessing.get_context(self._start)
            self._pool = ctx.Pool(self.workers, initializer=_start_worker,
                                  initargs=(os.getpid(), self._init, self._args))
        return self

    def map(self, fn, jobs, chunksize=1):
        """The results of ``fn(job)`` for every job, in order, as they come."""
        if self._pool is None:
            return map(fn, jobs)
        return self._pool.imap(fn, jobs, chunksize)

    def __exit__(self, exc_type, exc, tb):
        if self._pool is None:
            return False
        if exc_type is None:
            self._pool.close()
        else:
            self._pool.terminate()
        self._pool.join()
        self._pool = None
        return False
