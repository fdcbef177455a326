"""Tests for raybundle.progress.Progress: the tqdm bar behind the stages' ``progress(done, total)`` calls."""

from __future__ import annotations

import io

import pytest

from raybundle.progress import Progress


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_log_stream_redraws_every_tenth():
    out = io.StringIO()
    with Progress(40, "features", stream=out) as bar:
        for k in range(1, 41):
            bar(k, 40)
        assert bar.done == 40 and bar.total == 40
    draws = [d for d in out.getvalue().replace("\n", "\r").split("\r") if d]
    # The opening draw, one per tenth (4 steps) and the closing one: not one per call.
    assert 10 <= len(draws) <= 13
    assert draws[-1].startswith("features: 100%") and "40/40" in draws[-1]
    assert out.getvalue().endswith("\n")


def test_terminal_redraws_one_line():
    out = _Tty()
    with Progress(3, "match", stream=out) as bar:
        bar.advance()
        bar.advance(2)
    text = out.getvalue()
    assert text.count("\n") == 1 and text.endswith("\n")
    assert "3/3" in text


def test_total_can_change_and_close_is_idempotent():
    out = io.StringIO()
    bar = Progress(5, "pairs", stream=out)
    bar(2, 10)
    assert bar.total == 10 and bar.done == 2
    bar.close()
    bar.close()
    bar(7)  # after close: ignored, no error
    assert bar.done == 2 and out.getvalue().count("\n") == 1


def test_disabled_and_bad_input():
    out = io.StringIO()
    with Progress(5, stream=out, enabled=False) as bar:
        bar(5)
    assert out.getvalue() == ""
    with pytest.raises(ValueError):
        Progress(-1)
