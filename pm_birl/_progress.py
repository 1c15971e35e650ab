"""Progress bars of pm_birl's long steps: one helper over rich, used by every step.

Every long step of the package (a controller graph's growth, the iterative trajectory
fit, a navigation experiment, a study's tasks, the CLI's commands) opens its bar with
:func:`progress_bar` and takes one ``progressbar`` argument, resolved by
:func:`resolve`:

``None`` (the default where a step has one)
    Shown when the output (stderr) is a terminal or the code runs in a Jupyter notebook,
    silent otherwise (a pipe, a log file, CI, a test).
``True``
    Shown wherever the output goes; where it is not a terminal, as one text line per bar
    every :data:`LINE_INTERVAL_S` seconds and a last line when the bar closes.
``False``
    Silent.

How a shown bar is drawn:

- **terminal**: one rich live display on stderr. A bar opened inside another (the graph
  inside a navigation experiment) is a second line of the same display while it is open;
  the outermost bar's last state stays on screen. ``print`` and logging to
  ``sys.stderr`` go above the display.
- **Jupyter with ipywidgets** (``pip install pm_birl[jupyter]``): the same display as a
  live output widget, replaced at the end by the outermost bar's last state as text (so a
  notebook saved with its outputs keeps one line per bar).
- **Jupyter without ipywidgets**: one line, redrawn in place after a carriage return
  (which notebooks honour) at most every :data:`REDRAW_INTERVAL_S` seconds, showing the
  innermost open bar; rich's own live display would need ipywidgets there.
- **not a terminal, asked for**: text lines, as above, of every bar.

Another library's live display (PyMC's sampler bar, which draws on its own console) must
not draw while ours does in a terminal: wrap it in :func:`suspended`.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import threading
import time
from collections.abc import Iterator
from typing import Any

from pm_birl.errors import ParameterError

__all__ = [
    "Bar",
    "LINE_INTERVAL_S",
    "REDRAW_INTERVAL_S",
    "output_mode",
    "progress_bar",
    "resolve",
    "silenced",
    "suspended",
]

#: Seconds between two text lines of a bar asked for where the output is not a terminal.
LINE_INTERVAL_S = 10.0
#: Seconds between two redraws of the one-line bar of a notebook without ipywidgets.
REDRAW_INTERVAL_S = 0.5
#: Width of a bar drawn as text.
TEXT_WIDTH = 100

#: Output modes (:func:`output_mode`).
LIVE, OVERWRITE, LINES = "live", "overwrite", "lines"


def _stderr_console():
    from rich.console import Console

    return Console(stderr=True)


def output_mode() -> str:
    """How a bar would be drawn now: ``"live"``, ``"overwrite"`` or ``"lines"``.

    ``"live"``: stderr is a terminal (not ``TERM=dumb``), or a Jupyter kernel with
    ipywidgets installed; ``"overwrite"``: a Jupyter kernel without ipywidgets (one line
    redrawn after a carriage return); ``"lines"``: anything else (text lines).
    """
    console = _stderr_console()
    if console.is_jupyter:
        return LIVE if importlib.util.find_spec("ipywidgets") is not None else OVERWRITE
    if console.is_terminal and not console.is_dumb_terminal:
        return LIVE
    return LINES


def resolve(progressbar: bool | None, *, name: str = "progressbar") -> bool:
    """Whether a bar is shown: ``None`` is "in a terminal or a notebook" (see the module).

    Parameters
    ----------
    progressbar : bool or None
    name : str
        The argument's name, for the error.

    Returns
    -------
    bool
        False inside :func:`silenced`, whatever ``progressbar`` says.

    Raises
    ------
    ParameterError
        If ``progressbar`` is not True, False or None.
    """
    if progressbar is not None and not isinstance(progressbar, bool):
        raise ParameterError(
            f"`{name}` must be True, False or None (shown in a terminal or a notebook only), "
            f"got {progressbar!r}"
        )
    if getattr(_QUIET, "depth", 0):
        return False
    if progressbar is None:
        return output_mode() != LINES
    return progressbar


class _Display:
    """The one rich ``Progress`` that every open bar of this process adds a task to."""

    def __init__(self, mode: str):
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        self.mode = mode
        console = _stderr_console() if mode == LIVE else None
        self.progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("{task.fields[info]}"),
            console=console,
            refresh_per_second=4,
            # in Jupyter the live widget goes at the end and the last rows stay as text,
            # so that a notebook saved with its outputs shows them
            transient=console is not None and console.is_jupyter,
        )
        self.open: list[Any] = []  # task ids, outermost first
        self.last: dict[Any, float] = {}  # task id -> monotonic time of its last text
        self.line_open = False  # overwrite mode: a line without its newline yet

    def text(self, task_id) -> str:
        """One task's row as plain text."""
        from rich.console import Console

        buf = io.StringIO()
        Console(
            file=buf, width=TEXT_WIDTH, color_system=None, force_terminal=False,
            force_jupyter=False, highlight=False,
        ).print(self.row(task_id))  # fmt: skip
        return buf.getvalue().rstrip()

    def row(self, task_id):
        """One task's row, a rich renderable."""
        return self.progress.make_tasks_table([t for t in self.progress.tasks if t.id == task_id])

    def draw(self, task_id, *, force: bool = False) -> None:
        """Text modes: write the row of ``task_id`` if it is due (or ``force``)."""
        import sys

        if self.mode == LIVE:
            return
        if self.mode == OVERWRITE and self.open and task_id != self.open[-1]:
            return  # only the innermost bar has the line
        now = time.monotonic()
        interval = REDRAW_INTERVAL_S if self.mode == OVERWRITE else LINE_INTERVAL_S
        if not force and now - self.last.get(task_id, -float("inf")) < interval:
            return
        self.last[task_id] = now
        if self.mode == OVERWRITE:
            sys.stderr.write("\r" + self.text(task_id).ljust(TEXT_WIDTH))
            self.line_open = True
        else:
            sys.stderr.write(self.text(task_id) + "\n")
        sys.stderr.flush()

    def end_line(self) -> None:
        """Overwrite mode: finish the line being redrawn, so the next text starts afresh."""
        import sys

        if self.line_open:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self.line_open = False


_LOCK = threading.RLock()
_DISPLAY: _Display | None = None
_QUIET = threading.local()  # .depth: silenced() blocks open in this thread


@contextlib.contextmanager
def silenced() -> Iterator[None]:
    """No bar opens in this thread for a ``with`` block, whatever its ``progressbar``.

    The study's and calibration's workers run each task under it: a worker process
    inherits the terminal of the process that started it, and its bars would draw over
    the study's own.
    """
    _QUIET.depth = getattr(_QUIET, "depth", 0) + 1
    try:
        yield
    finally:
        _QUIET.depth -= 1


class Bar:
    """An open progress bar (from :func:`progress_bar`); a silent one does nothing."""

    def __init__(self, display: _Display | None = None, task_id=None):
        self._display = display
        self._task = task_id

    @property
    def shown(self) -> bool:
        """Whether this bar draws anything."""
        return self._display is not None

    def advance(self, steps: float = 1, *, info: str | None = None) -> None:
        """Move the bar on by ``steps``; ``info`` replaces the text after the bar."""
        self.update(advance=steps, info=info)

    def update(
        self,
        *,
        completed: float | None = None,
        total: float | None = None,
        advance: float | None = None,
        description: str | None = None,
        info: str | None = None,
    ) -> None:
        """Set the bar's position, total, description or the text after it."""
        if self._display is None:
            return
        fields = {} if info is None else {"info": info}
        with _LOCK:
            self._display.progress.update(
                self._task, completed=completed, total=total, advance=advance,
                description=description, **fields,
            )  # fmt: skip
            self._display.draw(self._task)


_SILENT = Bar()


@contextlib.contextmanager
def progress_bar(
    description: str,
    *,
    total: float | None,
    progressbar: bool | None = None,
    completed: float = 0,
) -> Iterator[Bar]:
    """Open a progress bar for the duration of a ``with`` block.

    Parameters
    ----------
    description : str
        The bar's label, e.g. ``"navigation graph"``.
    total : float or None
        The bar's full length (None: unknown, drawn as a pulse).
    progressbar : bool or None, default None
        Shown or not (:func:`resolve`: None is "in a terminal or a notebook").
    completed : float, default 0
        Where the bar starts (a resumed study's finished tasks).

    Yields
    ------
    Bar
        ``advance`` and ``update`` it; a silent bar takes the same calls.

    Raises
    ------
    ParameterError
        For a bad ``progressbar``.
    """
    global _DISPLAY
    if not resolve(progressbar):
        yield _SILENT
        return
    with _LOCK:
        if _DISPLAY is None:
            _DISPLAY = _Display(output_mode())
        display = _DISPLAY
        outer = display.open[-1] if display.open else None
        task = display.progress.add_task(description, total=total, completed=completed, info="")
        display.open.append(task)
        if display.mode == LIVE and outer is None:
            display.progress.start()
    try:
        yield Bar(display, task)
    finally:
        with _LOCK:
            display.draw(task, force=True)
            display.open.remove(task)
            if display.open:  # an inner bar: it goes, the outer one shows again
                display.progress.remove_task(task)
                if display.mode == OVERWRITE:
                    display.draw(display.open[-1], force=True)
            else:
                display.end_line()
                if display.mode == LIVE:
                    progress = display.progress
                    progress.stop()
                    if progress.live.transient:  # Jupyter: the widget went, a text row stays
                        progress.console.print(progress.make_tasks_table(progress.tasks))
                _DISPLAY = None


@contextlib.contextmanager
def suspended() -> Iterator[None]:
    """Stop drawing pm_birl's bars for a ``with`` block (another library's bar draws).

    In a terminal the open bars stay on screen as they were and are drawn anew below
    the block's output when it ends; elsewhere this only starts a fresh line.
    """
    with _LOCK:
        display = _DISPLAY
        live = display is not None and display.mode == LIVE and display.progress.live.is_started
        if live:
            display.progress.stop()
        elif display is not None:
            display.end_line()
    try:
        yield
    finally:
        if live:
            with _LOCK:
                if _DISPLAY is display and display.open:
                    display.progress.start()
