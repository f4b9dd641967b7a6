"""The one line a slow start prints, and the bar that cancels it."""

from __future__ import annotations

import io
import time

from ftc_gym.progress import progress_bar, slow_start_notice


def test_a_slow_start_says_what_it_is_doing_once() -> None:
    out = io.StringIO()
    with slow_start_notice("loading things", after=0.05, stream=out):
        time.sleep(0.3)
    assert out.getvalue() == "loading things ...\n"


def test_a_progress_bar_in_time_cancels_the_notice() -> None:
    out = io.StringIO()
    with slow_start_notice("loading things", after=0.2, stream=out):
        bar = progress_bar(range(3), file=io.StringIO())
        list(bar)
        time.sleep(0.4)
    assert out.getvalue() == ""


def test_disabled_or_fast_blocks_print_nothing() -> None:
    out = io.StringIO()
    with slow_start_notice("loading things", after=0.05, stream=out, enabled=False):
        time.sleep(0.2)
    with slow_start_notice("loading things", after=0.2, stream=out):
        pass
    time.sleep(0.3)
    assert out.getvalue() == ""
