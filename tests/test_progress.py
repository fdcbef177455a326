"""Tests for raybundle.progress.Progress: the terminal bar and the every-10 % log lines."""

from __future__ import annotations

import io

import pytest

from raybundle.progress import Progress


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_log_stream_prints_every_tenth():
    out = io.StringIO()
    with Progress(40, "features", stream=out) as bar:
        for k in range(1, 41):
            bar(k, 40)
    lines = out.getvalue().splitlines()
    assert len(lines) == 11  # the first step, then 10 %, 20 %, ..., 100 %
    assert lines[-1].startswith("features [") and " 40/40 " in lines[-1]
    assert "#" * 30 in lines[-1]


def test_terminal_redraws_one_line():
    out = _Tty()
    with Progress(3, "match", stream=out) as bar:
        bar.advance()
        bar.advance(2)
    text = out.getvalue()
    assert text.count("\r") == 2 and text.endswith("\n") and text.count("\n") == 1
    assert "3/3" in text


def test_disabled_and_bad_input():
    out = io.StringIO()
    with Progress(5, stream=out, enabled=False) as bar:
        bar(5)
    assert out.getvalue() == ""
    with pytest.raises(ValueError):
        Progress(-1)
    empty = io.StringIO()
    with Progress(0, stream=empty):
        pass
    assert "0/0" in empty.getvalue()
