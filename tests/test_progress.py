"""pm_birl._progress: silent where the output is not a terminal, shown when asked, drawn
live in a terminal (checked on a pseudo-terminal), one redrawn line in a notebook without
ipywidgets, and nothing under ``silenced``."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

import pm_birl._progress as progress
from pm_birl._progress import progress_bar, resolve, silenced, suspended
from pm_birl.errors import ParameterError


def _run(bar_kwargs, steps=3):
    with progress_bar("demo step", total=steps, **bar_kwargs) as bar:
        for i in range(steps):
            bar.advance(info=f"at {i}")
    return bar


def test_silent_by_default_when_the_output_is_not_a_terminal(capsys):
    # under pytest stderr is captured: a file, not a terminal
    assert progress.output_mode() == progress.LINES
    assert resolve(None) is False
    bar = _run({})
    assert not bar.shown
    out, err = capsys.readouterr()
    assert out == "" and err == ""
    _run({"progressbar": False})
    assert capsys.readouterr() == ("", "")


def test_shown_when_asked_as_text_lines(capsys, monkeypatch):
    monkeypatch.setattr(progress, "LINE_INTERVAL_S", 3600.0)  # no line falls due in the test
    bar = _run({"progressbar": True})
    assert bar.shown
    out, err = capsys.readouterr()
    assert out == ""  # progress goes to stderr, never into a command's output
    lines = err.splitlines()
    # the first update, then (the interval not yet passed) only the closing line
    assert len(lines) == 2, err
    assert lines[0].startswith("demo step") and "1/3" in lines[0] and "at 0" in lines[0]
    assert lines[1].startswith("demo step") and "3/3" in lines[1] and "at 2" in lines[1]
    assert "\r" not in err and "\x1b" not in err  # plain text in a file


def test_text_lines_come_every_interval(capsys, monkeypatch):
    monkeypatch.setattr(progress, "LINE_INTERVAL_S", 0.0)
    _run({"progressbar": True}, steps=4)
    lines = capsys.readouterr().err.splitlines()
    # one line per update, and the closing line
    assert [re.search(r" (\d)/4 ", line).group(1) for line in lines] == list("12344")


def test_bad_progressbar_is_a_named_error():
    with pytest.raises(ParameterError, match=r"`progressbar` must be True, False or None"):
        resolve("yes")
    with pytest.raises(ParameterError, match=r"`verbose` must be True, False or None.*got 1"):
        resolve(1, name="verbose")
    with pytest.raises(ParameterError, match="`progressbar`"):
        with progress_bar("x", total=1, progressbar="yes"):
            pass


def test_silenced_wins_over_asked(capsys):
    with silenced():
        assert resolve(True) is False
        bar = _run({"progressbar": True})
    assert not bar.shown
    assert capsys.readouterr() == ("", "")
    assert resolve(True) is True  # only for the block


def test_notebook_without_ipywidgets_redraws_one_line(capsys, monkeypatch):
    monkeypatch.setattr(progress, "output_mode", lambda: progress.OVERWRITE)
    monkeypatch.setattr(progress, "REDRAW_INTERVAL_S", 0.0)
    with progress_bar("outer", total=2, progressbar=True) as outer:
        outer.advance()
        with progress_bar("inner", total=2, progressbar=True) as inner:
            inner.advance()
            inner.advance()
        outer.advance()
    err = capsys.readouterr().err
    # one line for the outermost bar, redrawn after each carriage return with the state of
    # the innermost open bar, finished by one newline
    assert err.endswith("\n") and err.count("\n") == 1
    shown = [part.rstrip() for part in err[:-1].split("\r")[1:]]
    assert [part.split()[0] + " " + re.search(r"\d/2", part).group() for part in shown] == [
        "outer 1/2",
        "inner 1/2",
        "inner 2/2",
        "inner 2/2",  # its closing state
        "outer 1/2",  # the outer bar shows again
        "outer 2/2",
        "outer 2/2",  # its closing state
    ]


TERMINAL_SCRIPT = """
import sys, time
from pm_birl._progress import progress_bar, suspended
with progress_bar("outer step", total=2) as outer:  # progressbar=None: shown in a terminal
    with progress_bar("inner step", total=3) as inner:
        for _ in range(3):  # long enough for the display's refreshes (4 a second)
            time.sleep(0.5)
            inner.advance()
    with suspended():
        print("ANOTHER BAR HERE", file=sys.stderr, flush=True)
    outer.advance(2)
"""


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
def test_drawn_live_in_a_terminal():
    """On a pseudo-terminal the default (None) shows the bars with rich's live display."""
    main, secondary = os.openpty()
    env = {k: v for k, v in os.environ.items() if k not in ("TERM", "NO_COLOR", "CI")}
    env |= {"TERM": "xterm", "COLUMNS": "100"}
    proc = subprocess.run(
        [sys.executable, "-c", TERMINAL_SCRIPT],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=secondary,
        env=env,
        timeout=120,
        check=False,
    )
    os.close(secondary)
    chunks = []
    os.set_blocking(main, False)
    while True:
        try:
            chunk = os.read(main, 65536)
        except (BlockingIOError, OSError):
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(main)
    shown = b"".join(chunks).decode("utf-8", "replace")
    assert proc.returncode == 0, shown
    assert proc.stdout == b""
    assert "\x1b[?25l" in shown  # rich's live display hides the cursor while it draws
    assert "outer step" in shown and "inner step" in shown
    assert "ANOTHER BAR HERE" in shown
    # the display's last state: the outer bar alone, at its end (the inner bar has gone)
    last = shown.rsplit("ANOTHER BAR HERE", 1)[1]
    assert "outer step" in last and "2/2" in last and "inner step" not in last


def test_suspended_without_a_bar_is_harmless(capsys):
    with suspended():
        pass
    with progress_bar("x", total=1, progressbar=True), suspended():
        pass
    assert "x" in capsys.readouterr().err
