"""The training clock of a run: wall-clock and CPU seconds over every stretch of training, resumes included."""

from __future__ import annotations

import time


def _now() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


class TrainingClock:
    """Seconds of training of a run that may be stopped and resumed in another process.

    :meth:`start` at each training start, :meth:`stop` at its end (a stopped clock keeps its reading);
    :meth:`resume_from` takes back what a checkpoint said of the earlier stretches. CPU time is this process's
    (all its threads; subprocess envs excluded).
    """

    def __init__(self) -> None:
        self._before: tuple[float, float] | None = (0.0, 0.0)  # None: the earlier stretches' time is unknown
        self._start = _now()
        self._end: tuple[float, float] | None = None

    def start(self) -> None:
        self._start, self._end = _now(), None

    def stop(self) -> None:
        self._end = _now()

    def resume_from(self, seconds: float | None, cpu_seconds: float | None) -> None:
        """Count the earlier stretches' time (None for either: unknown, and so is every reading after)."""
        self._before = None if seconds is None or cpu_seconds is None else (float(seconds), float(cpu_seconds))

    def _reading(self, index: int) -> float | None:
        if self._before is None:
            return None
        now = self._end or _now()
        return self._before[index] + now[index] - self._start[index]

    @property
    def seconds(self) -> float | None:
        """Wall-clock seconds of training so far, over every stretch of the run."""
        return self._reading(0)

    @property
    def cpu_seconds(self) -> float | None:
        """CPU seconds of this process's training so far, over every stretch of the run."""
        return self._reading(1)
