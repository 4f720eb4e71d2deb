"""Progress of the command line's long jobs (wear runs, cycles, sweeps, optimisations).

rich's live bar on a terminal (and in a notebook). Elsewhere (output redirected to a log
file, a batch job on a cluster, a pipe) rich draws a live display only once, when it stops,
so a run of hours would print nothing until its end: there :class:`LoggedProgress` prints a
plain line of the same columns (the bar left out) when a task is added, when it finishes,
and between at most every ``interval`` seconds, each line carrying the elapsed time and the
ETA.

rich estimates a task's speed, and so its ETA, from the updates of the last
``speed_estimate_period`` seconds (30 s by default). A wear update at 256² takes 20–60 s, so
that window never holds two updates and the ETA stays blank (``-:--:--``); here the window is
:data:`SPEED_WINDOW`, several updates even of the slowest runs.
"""

from __future__ import annotations

from rich.progress import BarColumn, Progress, ProgressColumn, TaskID, TextColumn
from rich.text import Text

#: seconds of updates the speed (and so the ETA) is estimated from
SPEED_WINDOW = 900.0
#: the least seconds between two plain lines of one task (its first and last are always printed)
LOG_INTERVAL = 30.0


class LoggedProgress(Progress):
    """:class:`rich.progress.Progress` that prints a plain line per update where its console
    is not a terminal (then it draws no live display), at most one a task every ``interval``
    seconds besides the task's first and last. On a terminal it is rich's bar unchanged,
    but for the speed window (:data:`SPEED_WINDOW` by default)."""

    def __init__(self, *columns: str | ProgressColumn, interval: float = LOG_INTERVAL,
                 speed_estimate_period: float = SPEED_WINDOW, **kwargs) -> None:
        super().__init__(*columns, speed_estimate_period=speed_estimate_period, **kwargs)
        # a notebook keeps rich's own live display
        self.plain = not (self.console.is_terminal or self.console.is_jupyter)
        if self.plain:
            self.disable = True  # no live display: the lines below instead
        self.interval = float(interval)
        self._logged: dict[TaskID, tuple[float, float]] = {}  # task: (clock, completed)

    def add_task(self, description: str, *args, **kwargs) -> TaskID:
        task_id = super().add_task(description, *args, **kwargs)
        self._log(task_id, force=True)
        return task_id

    def update(self, task_id: TaskID, **kwargs) -> None:
        super().update(task_id, **kwargs)
        self._log(task_id)

    def advance(self, task_id: TaskID, advance: float = 1) -> None:
        super().advance(task_id, advance)
        self._log(task_id)

    def line(self, task_id: TaskID) -> str:
        """The task's columns as one plain line (the bar and other graphics left out)."""
        task = self._tasks[task_id]
        parts = []
        for col in self.columns:
            col = TextColumn(col) if isinstance(col, str) else col
            if isinstance(col, BarColumn):
                continue
            r = col.render(task)
            if isinstance(r, Text) and r.plain.strip():
                parts.append(r.plain.strip())
        return " ".join(parts)

    def _log(self, task_id: TaskID, force: bool = False) -> None:
        if not self.plain:
            return
        task = self._tasks[task_id]
        now = self.get_time()
        last = self._logged.get(task_id)
        if not force and last is not None:
            finished = task.total is not None and task.completed >= task.total
            if task.completed == last[1] or (not finished and now - last[0] < self.interval):
                return
        self._logged[task_id] = (now, task.completed)
        self.console.print(self.line(task_id), markup=False, highlight=False, soft_wrap=True)
