"""A headless Chromium driven over the DevTools protocol (websockets), for the site's tests: open
a page from disk, wait for its script to mark it ready, evaluate JavaScript in it (the page's own
functions: the episode player's step, a table's filter), read the browser's own timing, and
collect every console error, uncaught exception and browser warning (a lost WebGL context is
logged as one). No virtual time: what a test measures is what a user waits."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import time
import urllib.request
from pathlib import Path


def find_browser() -> str | None:
    """Debian's chromium-headless-shell (or another Chromium) where one is installed."""
    import os

    for name in ("chromium-headless-shell", "chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    for p in ("/usr/lib/chromium/chromium-headless-shell", "/usr/lib/chromium/headless_shell"):
        if os.access(p, os.X_OK):
            return p
    return None


class Browser:
    """One headless browser with one tab: `with Browser(exe, profile) as b: b.open(page)`."""

    def __init__(self, exe: str, profile: Path, *, width: int = 1200, height: int = 900):
        self.exe, self.profile, self.size = exe, Path(profile), (width, height)
        self.proc = None
        self.ws = None
        self._id = 0
        self.events: list[dict] = []

    def __enter__(self) -> "Browser":
        from websockets.sync.client import connect

        self.proc = subprocess.Popen(
            [self.exe, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
             "--use-angle=swiftshader", "--allow-file-access-from-files", "--remote-debugging-port=0",
             f"--user-data-dir={self.profile}", f"--window-size={self.size[0]},{self.size[1]}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
        port, t0 = None, time.monotonic()
        while port is None and time.monotonic() - t0 < 60:
            line = self.proc.stderr.readline()
            m = re.search(r"DevTools listening on ws://[^:]+:(\d+)/", line)
            if m:
                port = int(m.group(1))
            elif not line and self.proc.poll() is not None:
                break
        if port is None:
            self.close()
            raise RuntimeError("the browser did not open its DevTools port")
        # the browser writes to stderr for as long as it runs: drained so that it never blocks
        import threading

        threading.Thread(target=lambda: [None for _ in self.proc.stderr], daemon=True).start()
        tabs = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30).read())
        tab = next(t for t in tabs if t.get("type") == "page")
        import contextlib

        self._stack = contextlib.ExitStack()  # websockets wants its connection used as a context manager
        self.ws = self._stack.enter_context(connect(tab["webSocketDebuggerUrl"], max_size=None, open_timeout=30))
        for domain in ("Page", "Runtime", "Log"):
            self.call(f"{domain}.enable")
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the socket and kill the browser's whole process group: its renderer and GPU
        processes too, which outlive a killed parent and go on drawing (they loaded a 2-core host
        to 29 before this)."""
        import os
        import signal

        if self.ws is not None:
            self._stack.close()
            self.ws = None
        if self.proc is not None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(timeout=30)

    def call(self, method: str, timeout: float = 60, **params) -> dict:
        """Send one DevTools command and return its result (events that arrive meanwhile are kept)."""
        self._id += 1
        me = self._id
        self.ws.send(json.dumps({"id": me, "method": method, "params": params}))
        end = time.monotonic() + timeout
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.1, end - time.monotonic())))
            if msg.get("id") == me:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def js(self, expression: str, timeout: float = 60):
        """The value of a JavaScript expression in the page (promises awaited), or RuntimeError
        with the exception it raised."""
        r = self.call("Runtime.evaluate", timeout=timeout, expression=expression, returnByValue=True,
                      awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression[:80]}: {r['exceptionDetails'].get('exception', {}).get('description')}")
        return r["result"].get("value")

    def open(self, page: Path, *, timeout: float = 60) -> float:
        """Load page (a file) and wait until its script marks it ready -> seconds that took, by
        the browser's own clock (navigation start to the `mvp-ready` performance mark)."""
        self.events.clear()
        self.call("Page.navigate", url=Path(page).resolve().as_uri())
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                if self.js("document.readyState === 'complete' && document.documentElement.dataset.ready === '1'"):
                    break
            except RuntimeError:  # the document is being replaced
                pass
            time.sleep(0.05)
        else:
            raise TimeoutError(f"{page}: not ready in {timeout} s")
        return self.js("performance.getEntriesByName('mvp-ready')[0].startTime") / 1000

    def wait_for(self, expression: str, *, timeout: float = 30) -> float:
        """Wait until expression is true in the page -> seconds waited (ours)."""
        t0 = time.monotonic()
        while not self.js(expression):
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"{expression}: not true in {timeout} s")
            time.sleep(0.05)
        return time.monotonic() - t0

    def problems(self) -> list[str]:
        """Every uncaught exception, console error and browser warning or error since the page was
        opened (drained from the socket first), one line each; the page's error hook's too."""
        try:
            while True:
                self.events.append(json.loads(self.ws.recv(timeout=0.2)))
        except TimeoutError:
            pass
        out = []
        for ev in self.events:
            m, p = ev.get("method"), ev.get("params", {})
            if m == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                out.append("exception: " + str(d.get("exception", {}).get("description") or d.get("text")))
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "warning", "assert"):
                out.append(f"console {p['type']}: " + " ".join(str(a.get("value", a.get("description"))) for a in p.get("args", [])))
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") in ("error", "warning"):
                out.append(f"browser {p['entry']['level']}: {p['entry'].get('text')}")
        hook = self.js("document.documentElement.getAttribute('data-js-errors')")
        if hook:
            out.append("page hook: " + hook)
        return out
