"""Progress on stderr for people at a terminal; nothing in CI and pipes."""
from __future__ import annotations

import os
import sys


def show_progress() -> bool:
    """Progress bars only for people: stderr is a terminal and not CI."""
    return sys.stderr.isatty() and not os.environ.get("CI")


class Progress:
    """A one-line progress bar on stderr, or nothing."""

    def __init__(self, label: str, total: int, enabled: bool | None = None):
        self.label, self.total = label, max(total, 1)
        self.enabled = show_progress() if enabled is None else enabled
        self._last = -1

    def __call__(self, done: int, total: int | None = None):
        if not self.enabled:
            return
        pct = int(100 * done / self.total)
        if pct != self._last:
            self._last = pct
            bar = "#" * (pct // 4)
            sys.stderr.write(f"\r{self.label} [{bar:<25}] {pct:3d}% ({done}/{self.total})")
            sys.stderr.flush()

    def close(self):
        if self.enabled and self._last >= 0:
            sys.stderr.write("\n")
