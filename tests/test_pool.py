"""Nothing a command starts outlives it (issue 27): worker pools die with their parent."""

import os
import signal
import subprocess
import sys
import time

import pytest

from ncsgs.pool import WorkerPool


def _stat(pid):
    """(state, parent pid, start time) of a process, or None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            stat = f.read()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2:].split()
    return fields[0], int(fields[1]), fields[19]


def _children(pid) -> dict:
    """{pid: start time} of the live processes whose parent is ``pid``."""
    stats = {int(e): _stat(e) for e in os.listdir("/proc") if e.isdigit()}
    return {c: s[2] for c, s in stats.items() if s is not None and s[1] == pid and s[0] != "Z"}


def _alive(procs: dict) -> list:
    """The processes of ``procs`` ({pid: start time}) still running (a reused pid is not)."""
    return [pid for pid, start in procs.items()
            if (s := _stat(pid)) is not None and s[2] == start and s[0] != "Z"]


def _wait(predicate, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    return predicate()


@pytest.mark.slow
def test_killing_generate_mid_synthesis_leaves_no_process(tmp_path):
    """SIGKILL to `ncsgs generate` while its pool solves the syntheses (an empty cache and a
    new parameter set): its workers are gone within a second."""
    env = {**os.environ, "NCSGS_CACHE": str(tmp_path / "cache")}
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from ncsgs.cli import main; "
                             "sys.exit(main(sys.argv[1:]))", "generate", "--param", "m_k=0.0087",
                             "--out", str(tmp_path / "out")], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        workers = _wait(lambda: _children(proc.pid) if len(_children(proc.pid)) >= 2 else {},
                        120)
        assert len(workers) >= 2, proc.stderr.read().decode() if proc.poll() is not None else ""
        time.sleep(1.0)                           # well into the solves
        assert proc.poll() is None
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert _wait(lambda: not _alive(workers), 5), _alive(workers)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()


def _sleep(seconds):
    time.sleep(seconds)
    return os.getpid()


def _new_children(before: dict) -> dict:
    """This process's children that ``before`` did not have (an earlier test's long-lived
    helpers, such as multiprocessing's resource tracker, are not the pool's)."""
    return {p: t for p, t in _children(os.getpid()).items() if before.get(p) != t}


def test_a_pool_ends_with_its_block():
    """The workers are joined on a normal exit and terminated on an exception."""
    before = _children(os.getpid())
    with WorkerPool(2) as pool:
        pids = set(pool.map(_sleep, [0.01] * 4))
        workers = _new_children(before)
    assert pids and set(workers) >= pids and _wait(lambda: not _alive(workers), 5), _alive(workers)
    with pytest.raises(KeyboardInterrupt):
        with WorkerPool(2) as pool:
            workers = _new_children(before)
            raise KeyboardInterrupt
    assert workers and _wait(lambda: not _alive(workers), 5), _alive(workers)
