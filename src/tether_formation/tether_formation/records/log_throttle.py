"""At most one log line per kind of error per period, each with its count (ROS-free).

A flood of bad input (345 000 malformed commands in 10 s, say) must not become a flood
of log lines. :class:`LogThrottle` lets the first error of a kind through and then at
most one line per ``period_s``; a line that stands for several errors says how many. The
counts in the lines add up to every error offered, once :meth:`LogThrottle.flush` has
let the last ones out.
"""

from __future__ import annotations

from dataclasses import dataclass
import math


@dataclass
class _Kind:
    last_line: float = -math.inf  # wall time of the last line, s
    pending: int = 0              # errors since that line, not logged yet
    latest: str = ''              # the latest of them


class LogThrottle:
    """Decides which errors are logged, per kind.

    Parameters
    ----------
    period_s : float
        Shortest wall time between two lines of one kind, s.
    """

    def __init__(self, period_s: float = 1.0) -> None:
        if not period_s > 0.0:
            raise ValueError(f'period_s must be > 0, got {period_s}')
        self.period_s = period_s
        self._kinds: dict[str, _Kind] = {}

    def offer(self, kind: str, reason: str, now: float) -> str | None:
        """Return the line to log for this error now, or None (it is counted for later).

        Parameters
        ----------
        kind : str
            What kind of error this is (e.g. ``'malformed command'``); errors of one kind
            share the limit whatever their text.
        reason : str
            The error's text.
        now : float
            Wall time, s.
        """
        entry = self._kinds.setdefault(kind, _Kind())
        entry.pending += 1
        entry.latest = reason
        if now - entry.last_line < self.period_s:
            return None
        return self._line(entry, now)

    def flush(self, now: float) -> list[str]:
        """Return the lines of the kinds whose unlogged errors may be logged now.

        Call it now and then (each /diagnostics message, say), so that the count of the
        end of a flood reaches the log too. Kinds quiet for a period are forgotten.
        """
        lines = []
        for kind, entry in list(self._kinds.items()):
            if now - entry.last_line < self.period_s:
                continue
            if entry.pending:
                lines.append(self._line(entry, now))
            else:
                del self._kinds[kind]
        return lines

    @property
    def pending(self) -> int:
        """Errors counted but not in a line yet."""
        return sum(entry.pending for entry in self._kinds.values())

    @staticmethod
    def _line(entry: _Kind, now: float) -> str:
        count, since = entry.pending, now - entry.last_line
        entry.pending, entry.last_line = 0, now
        if count == 1:
            return entry.latest
        return (f'{entry.latest} [{count} errors of this kind since the last line '
                f'{since:.1f} s ago; this is the latest]')
