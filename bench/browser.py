"""A headless Chromium page (Debian's /usr/bin/chromium, software WebGL) driven by Playwright from a
process of its own, for the studio's benchmarks: Playwright's client (its greenlets and the pipe to
its driver) then takes no time of the studio's process and its GIL — run in a thread of the studio's
process it starved the stream of a rig now and then, and its bus watchdog tripped (7 of 8 runs of
bench/studio.py --rig).

    with Browser(args=ARGS, viewport=(1100, 640), nice=10) as page:   # the browser under nice 10
        page.goto(url)
        page.wait_button("E-STOP")                # visible (its label; exact)
        page.evaluate("x => x + 1", 1)            # any Playwright call below, by name, its result back
        page.click_button("E-STOP")               # no wait after
        page.browser_pids()                       # the browser's processes (Playwright's driver, Chromium's)

Every call is a request over a pipe answered by the child; an error in the child comes back as a
`BrowserError` with its message.
"""

from __future__ import annotations

import multiprocessing
import os
from multiprocessing.connection import Connection
from typing import Any

CHROMIUM = "/usr/bin/chromium"
#: how long (s) a call may take before the parent gives up on the child
CALL_TIMEOUT_S = 600.0


class BrowserError(RuntimeError):
    """A call the browser's process failed (its message), or the process gone."""


def _descendants(root: int) -> list[int]:
    """The processes under `root`."""
    children: dict[int, list[int]] = {}
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                with open(f"/proc/{entry.name}/stat") as f:
                    parent = int(f.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
            children.setdefault(parent, []).append(int(entry.name))
    out, todo = [], list(children.get(root, []))
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo += children.get(pid, [])
    return out


def _serve(conn: Connection, args: list[str], viewport: tuple[int, int], nice: int) -> None:
    """The child: launch the browser and one page, then answer requests (op, args) until None."""
    if nice:
        os.nice(nice)                    # Playwright's driver and Chromium inherit it
    from playwright.sync_api import sync_playwright
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=args)
        try:
            page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
            page.set_default_timeout(120_000)          # a loaded machine's software WebGL page is slow
            ops = {
                "goto": lambda url: [page.goto(url)] and None,
                "evaluate": page.evaluate,
                "wait_for_timeout": page.wait_for_timeout,
                "wait_button": lambda name, timeout_ms: page.get_by_role("button", name=name, exact=True).wait_for(
                    state="visible", timeout=timeout_ms),
                "click_button": lambda name: page.get_by_role("button", name=name, exact=True).click(
                    no_wait_after=True),
                "mouse_click": page.mouse.click,
                "press": page.keyboard.press,
                "wait_for_function": lambda js, arg, timeout_ms: page.wait_for_function(
                    js, arg=arg, polling="raf", timeout=timeout_ms).json_value(),
                "browser_pids": lambda: _descendants(os.getpid()),
            }
            conn.send(("ready", None))
            while True:
                request = conn.recv()
                if request is None:
                    return
                op, call_args = request
                try:
                    conn.send(("ok", ops[op](*call_args)))
                except Exception as e:  # noqa: BLE001 - the parent raises it
                    conn.send(("error", f"{op}: {type(e).__name__}: {e}"))
        finally:
            browser.close()


class Browser:
    """One page of a headless Chromium in a process of its own (see the module doc); `nice`: its
    processes' niceness added."""

    def __init__(self, args: list[str], viewport: tuple[int, int] = (1100, 640), nice: int = 0):
        ctx = multiprocessing.get_context("spawn")     # a fresh interpreter: nothing of the studio's
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, args=(child, args, viewport, nice), name="bench-browser",
                                   daemon=True)
        self.process.start()
        child.close()
        self._answer()

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _answer(self) -> Any:
        if not self._conn.poll(CALL_TIMEOUT_S):
            raise BrowserError(f"the browser's process did not answer within {CALL_TIMEOUT_S:g} s")
        try:
            kind, value = self._conn.recv()
        except EOFError:
            raise BrowserError(f"the browser's process ended (exit {self.process.exitcode})") from None
        if kind == "error":
            raise BrowserError(value)
        return value

    def call(self, op: str, *args: Any) -> Any:
        self._conn.send((op, args))
        return self._answer()

    def goto(self, url: str) -> None:
        self.call("goto", url)

    def evaluate(self, js: str, arg: Any = None) -> Any:
        return self.call("evaluate", js, arg)

    def wait_for_timeout(self, ms: float) -> None:
        self.call("wait_for_timeout", ms)

    def wait_button(self, name: str, timeout_ms: float = 120_000) -> None:
        self.call("wait_button", name, timeout_ms)

    def click_button(self, name: str) -> None:
        self.call("click_button", name)

    def mouse_click(self, x: float, y: float) -> None:
        self.call("mouse_click", x, y)

    def press(self, key: str) -> None:
        self.call("press", key)

    def wait_for_function(self, js: str, arg: Any = None, timeout_ms: float = 60_000) -> Any:
        """`js(arg)`'s first truthy value, polled every animation frame."""
        return self.call("wait_for_function", js, arg, timeout_ms)

    def browser_pids(self) -> list[int]:
        """The browser's processes (Playwright's driver, Chromium's: under the child, not the child)."""
        return self.call("browser_pids")

    def close(self) -> None:
        """Close the browser and end its process (idempotent)."""
        if self.process.is_alive() and not self._conn.closed:
            try:
                self._conn.send(None)
            except OSError:
                pass
            self.process.join(30)
        if self.process.is_alive():
            self.process.terminate()       # the one process this started
            self.process.join(5)
        self._conn.close()
