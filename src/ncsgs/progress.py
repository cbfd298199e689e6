"""Progress of long work: a tqdm bar on a terminal, a line every ``LOG_EVERY`` seconds in a
log (stderr redirected to a file or a pipe: CI, nohup), or nothing."""

from __future__ import annotations

import sys
import time

from tqdm import tqdm

#: seconds between two progress lines when stderr is not a terminal
LOG_EVERY = 30.0


class _NullBar:
    def update(self, n=1):
        pass

    def close(self):
        pass

    def __call__(self, n=1):
        self.update(n)


class _LogBar(_NullBar):
    """``desc: 12/30 alpha (40 %), 35 s elapsed, about 52 s left`` on stderr, at most every
    ``every`` seconds, and once at the end if a line was printed before."""

    def __init__(self, total, desc, unit, every, stream):
        self.total, self.desc, self.unit, self.every, self.stream = total, desc, unit, every, stream
        self.done, self.t0 = 0, time.monotonic()
        self.last, self.printed = self.t0, False

    def _line(self, now):
        elapsed = now - self.t0
        if self.total:
            left = elapsed * (self.total - self.done) / self.done if self.done else float("nan")
            text = (f"{self.desc}: {self.done}/{self.total} {self.unit} "
                    f"({100 * self.done / self.total:.0f} %), {elapsed:.0f} s elapsed"
                    + (f", about {left:.0f} s left" if left == left else ""))
        else:
            text = f"{self.desc}: {self.done} {self.unit}, {elapsed:.0f} s elapsed"
        print(text, file=self.stream, flush=True)
        self.last, self.printed = now, True

    def update(self, n=1):
        self.done += n
        now = time.monotonic()
        if now - self.last >= self.every:
            self._line(now)

    def close(self):
        if self.printed:
            self._line(time.monotonic())


def progress_bar(total, enabled=True, desc="ncsgs", unit="step", every=LOG_EVERY, stream=None):
    """A callable progress: ``bar(n)`` advances it, ``bar.close()`` ends it.

    Parameters
    ----------
    total : int or None
        The work's size (None: unknown).
    enabled : bool
        False: nothing at all.
    desc, unit : str
        The bar's name and its unit.
    every : float
        Seconds between the lines written when ``stream`` is not a terminal.
    stream : file, optional
        Default ``sys.stderr``: a tqdm bar on a terminal, lines otherwise.

    Returns
    -------
    callable
    """
    if not enabled:
        return _NullBar()
    stream = sys.stderr if stream is None else stream
    if not (hasattr(stream, "isatty") and stream.isatty()):
        return _LogBar(total, desc, unit, every, stream)
    bar = tqdm(total=total, unit=unit, desc=desc, leave=False, file=stream)

    class _Bar(_NullBar):
        def update(self, n=1):
            bar.update(n)

        def close(self):
            bar.close()
    return _Bar()
