"""Helpers of the live input tests."""

import time

from poda_hw.live.inbox import Inbox


def commands(box: Inbox, n: int, timeout_s: float = 5.0) -> list[str]:
    """The next `n` commands put in `box` (as text), waiting up to `timeout_s` for them."""
    got: list[str] = []
    end = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < end:
        got += [str(a.command) for a in box.take()]
        time.sleep(0.005)
    return got
