"""Clock steps of a dense fixed-rate input (the 200 Hz gyro), told from a lagging host.

:class:`lct_ff.ros.gates.StampGate` measures a step of a *sparse* source (the 1 Hz ADCS) from
the change of its offset from the node clock and snaps it to the source's period: the period
(1 s) is far above the arrival jitter, so the nearest whole period is the right one. On a
dense source (5 ms period) the arrival jitter of a loaded host (samples arriving in bursts
50-300 ms late) spans tens of periods, so that snap picks the wrong sample, and a burst breaks
any rule that wants consecutive samples to arrive as far apart as they are stamped.

Here the step comes from the stamps' own grid instead. The new time line starts with the
first stamp refused after the last accepted one and goes on while its stamps do (later, on its
grid; their arrival delays are not asked, a stall makes a steady line's samples late); with no
sample lost across the step, the step is that first stamp's increment minus one period,
exactly. The arrival times decide only how many samples were lost across it: none unless the
offset change measured from them (the least delayed sample of the old line's last
:data:`DENSE_WINDOW_S` against the least delayed of the new line) falls short of the grid's
answer by more than the tolerance plus the arrival jitter this stream showed (the spread of
its offsets over that window); then they count the lost periods (the step is then good to
that jitter only, and the gate says so). A new line confirms after it has run for
:data:`DENSE_WINDOW_S` of node clock, with at least ``step_samples`` samples, steadily: over
the last window its stamps advanced as far as the node clock did (a burst of old samples
arrives at once and is no step), and its offset differs from the old line's by more than the
tolerance. A step back shorter than the window brings the new line's stamps past the old
line's last one: they are held (``step_pending``) when the first of them is the new line's next
sample after a steady run, so the stream is not taken up again unmapped; a stray stamp does
not hold the live stream. A step forward is seen when its stamps are refused as ahead of the
node clock (``max_future_s``); one smaller than the node's lag plus that limit is not told
from a backlog of late samples followed by the live ones (both: stamps and arrival offsets
jump forward together), and is taken as the backlog: a backlog taken for a step would map a
correct stream by seconds.
"""
from __future__ import annotations

from collections import deque

#: the window (s of node clock) over which a dense stream's arrival jitter and least delay
#: are measured, and how long a new time line must run before it confirms a step
DENSE_WINDOW_S = 0.5


class DenseStepDetector:
    """The old time line's arrival window and the candidate new line of one dense input.

    All times in ns; offsets are (stamp mapped by the step in force) - node clock.

    Parameters
    ----------
    tolerance_ns : int
        The gate's clock-step tolerance (:data:`lct_ff.ros.gates.CLOCK_STEP_TOLERANCE_S`).
    min_samples : int
        At least this many samples on the new line (the gate's ``step_samples``).
    """

    def __init__(self, tolerance_ns: int, min_samples: int):
        self.tol = int(tolerance_ns)
        self.min_samples = int(min_samples)
        self.window_ns = int(DENSE_WINDOW_S * 1e9)
        self._win: deque[tuple[int, int]] = deque()    # accepted: (node clock, offset)
        #: the candidate new line: (mapped stamp, node clock) of its last two windows
        self.line: deque[tuple[int, int]] = deque()
        self._first: tuple[int, int] = (0, 0)          # its first sample
        self._band: tuple[int, int] | None = None       # old line's (lo, hi) at line opening
        #: samples lost across the last step, counted from arrival times (0: exact)
        self.lost = 0
        #: the arrival jitter (ns) the last step's lost-sample count was judged against
        self.jitter_ns = 0

    # ------------------------------------------------------------------ the old line
    def accepted(self, t_ns: int, now_ns: int) -> None:
        """A sample accepted on the time line in force (closes any candidate line)."""
        self._win.append((now_ns, t_ns - now_ns))
        while self._win and self._win[0][0] < now_ns - self.window_ns:
            self._win.popleft()
        self.line.clear()

    def clear(self) -> None:
        self._win.clear()
        self.line.clear()

    def band(self) -> tuple[int, int] | None:
        """(least, most) offset of the old line over the window: (lo, hi)."""
        if self._band is not None and self.line:
            return self._band
        if not self._win:
            return None
        offs = [o for _, o in self._win]
        return min(offs), max(offs)

    def slack(self, band) -> int:
        """The tolerance plus the arrival jitter the old line showed over the window."""
        return self.tol + (band[1] - band[0])

    # ------------------------------------------------------------------ a new line
    def continues(self, t_ns: int, now_ns: int, period_ns: int) -> bool:
        """Is ``t_ns`` (mapped by the step in force) a later stamp of the candidate line, on
        its grid (samples lost inside the line are allowed)? Its offset from the node clock
        is not asked: a stall of the host makes a steady line's samples arrive late."""
        if not self.line:
            return False
        last = self.line[-1][0]
        if t_ns <= last:
            return False
        phase = (t_ns - last) % period_ns
        return min(phase, period_ns - phase) <= 0.1 * period_ns

    def steady(self, t_ns: int, now_ns: int, period_ns: int) -> bool:
        """Is ``t_ns`` the very next sample of a candidate line that has run steadily: at
        least ``min_samples`` samples, its stamps advanced as far as the node clock did (to
        the tolerance plus the old line's jitter)? A run of steadily stamped samples is; a
        stray stamp, or one the live stream is not contiguous with, is not."""
        if not self.line or self._band is None:
            return False
        first, n_first = self._first
        last = self.line[-1][0]
        return (abs((t_ns - last) - period_ns) <= 0.1 * period_ns
                and self._count(last, first, period_ns) >= self.min_samples
                and abs((t_ns - first) - (now_ns - n_first)) <= self.slack(self._band))

    def near_old(self, t_ns: int, now_ns: int) -> bool:
        """Is ``t_ns`` at the old line's offset (to the tolerance)?"""
        band = self.band()
        if band is None:
            return True
        off = t_ns - now_ns
        return band[0] - self.tol <= off <= band[1] + self.tol

    def add(self, t_ns: int, now_ns: int, ref_ns: int, period_ns: int) -> int | None:
        """One sample (mapped by the step in force) refused on the old line; the step (ns,
        to add to the one in force) once the new line confirms, else None.

        ``ref_ns`` is the last stamp accepted on the old line, ``period_ns`` its period.
        The line starts at the first refused stamp and goes on while its stamps do (later,
        on its grid); a stamp that does not starts it again from there."""
        if self.line and t_ns == self.line[-1][0]:
            return None                                 # the same sample again
        if not self.continues(t_ns, now_ns, period_ns):
            self._band = self.band() if self._win else None
            self.line.clear()
            self._first = (t_ns, now_ns)
        self.line.append((t_ns, now_ns))
        while self.line[0][1] < now_ns - 2 * self.window_ns:
            self.line.popleft()                         # the first is kept in _first
        first, n_first = self._first
        if (self._band is None or now_ns - n_first < self.window_ns
                or self._count(t_ns, first, period_ns) < self.min_samples):
            return None
        band = self._band
        s = self.slack(band)
        # steady: over the last window of arrivals the stamps advanced as far as the node
        # clock did (a burst of old samples arrives at once); else wait for it to settle
        recent = [(r, n) for r, n in self.line if n >= now_ns - self.window_ns]
        r0, n0 = recent[0]
        if now_ns - n0 < 0.5 * self.window_ns or abs((t_ns - r0) - (now_ns - n0)) > s:
            return None
        # the offset change, least delayed against least delayed (a delay only ever makes a
        # stamp look older)
        by_arrival = max(r - n for r, n in self.line) - band[1]
        if abs(by_arrival) < self.tol:
            self.line.clear()          # the same offset as before: no step
            return None
        by_grid = first - ref_ns - period_ns            # no sample lost across the step
        residual = by_grid - by_arrival                 # ~ the periods lost, or jitter
        lost = round(residual / period_ns) if residual > s else 0
        self.lost, self.jitter_ns = lost, band[1] - band[0]
        self.line.clear()
        self._win.clear()
        return by_grid - lost * period_ns

    @staticmethod
    def _count(t_ns: int, first_ns: int, period_ns: int) -> int:
        """Samples of the line so far, on its grid (``step_samples`` is a count)."""
        return round((t_ns - first_ns) / period_ns) + 1
