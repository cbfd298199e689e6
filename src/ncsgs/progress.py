"""A progress bar for long work (tqdm, on a terminal only), or nothing."""

from __future__ import annotations

from tqdm import tqdm


class _NullBar:
    def update(self, n=1):
        pass

    def close(self):
        pass

    def __call__(self, n=1):
        self.update(n)


def progress_bar(total, enabled=True, desc="ncsgs", unit="step"):
    """A callable bar: ``bar(n)`` advances it, ``bar.close()`` ends it (stderr, tty only)."""
    if not enabled:
        return _NullBar()
    bar = tqdm(total=total, unit=unit, desc=desc, leave=False, disable=None)

    class _Bar(_NullBar):
        def update(self, n=1):
            bar.update(n)

        def close(self):
            bar.close()
    return _Bar()
