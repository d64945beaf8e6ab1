"""Open a page in headless Chromium and report what a reader's browser saw.

The DevTools protocol runs over ``--remote-debugging-pipe`` (file descriptors 3 and 4 of the
browser, NUL-terminated JSON messages): no port, no websocket library, nothing installed. The
page is loaded in a fresh profile; console errors, uncaught exceptions and browser log errors
(a blocked fetch, a Content-Security-Policy refusal) are collected while it loads, then a
script asks the DOM for the sections and images, and a PNG screenshot of the whole page is taken.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Names the Debian and other distributions give the browser.
CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")

_PROBE = """JSON.stringify({
  sections: Array.from(document.querySelectorAll('section')).map(s => s.id),
  headings: Array.from(document.querySelectorAll('h2')).map(h => h.textContent),
  images: Array.from(document.images).map(i => ({
    alt: i.alt, complete: i.complete, width: i.naturalWidth, height: i.naturalHeight,
    data: i.src.startsWith('data:image/png;base64,'),
    section: (i.closest('section') || {}).id || ''})),
  tables: document.querySelectorAll('table').length,
  resources: performance.getEntriesByType('resource').map(e => e.name),
  scripts: document.scripts.length,
  height: document.documentElement.scrollHeight,
})"""


def find_chromium() -> str | None:
    """The browser's executable (``$CHROMIUM`` first), or None."""
    env = os.environ.get("CHROMIUM")
    if env:
        return env if shutil.which(env) else None
    for name in CANDIDATES:
        found = shutil.which(name)
        if found:
            return found
    return None


@dataclass
class PageVisit:
    """What the browser saw of one page."""

    errors: list[str] = field(default_factory=list)
    """Console errors, uncaught exceptions and browser log errors."""
    warnings: list[str] = field(default_factory=list)
    dom: dict[str, Any] = field(default_factory=dict)
    screenshot_png: bytes = b""


class BrowserError(RuntimeError):
    """The browser did not answer as the protocol says."""


def _high_fd(fd: int) -> int:
    """``fd`` duplicated to a number >= 10 (so the child's dup2 onto 3 and 4 cannot clash)."""
    high = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10)
    os.close(fd)
    return int(high)


class _Pipe:
    def __init__(self, executable: str, profile: Path) -> None:
        to_browser_r, to_browser_w = (_high_fd(fd) for fd in os.pipe())
        from_browser_r, from_browser_w = (_high_fd(fd) for fd in os.pipe())

        def wire() -> None:  # runs in the child before exec
            os.dup2(to_browser_r, 3)
            os.dup2(from_browser_w, 4)

        args = [
            executable,
            "--headless",
            "--remote-debugging-pipe",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--disable-extensions",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            "--no-default-browser-check",
            "--mute-audio",
            "--hide-scrollbars",
            "--window-size=1280,900",
            f"--user-data-dir={profile}",
            "about:blank",
        ]
        self.proc = subprocess.Popen(
            args,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=wire,  # noqa: PLW1509 (the test process starts no threads meanwhile)
            close_fds=False,  # keeps the dup2'd 3 and 4; Python's own fds are not inheritable
        )
        os.close(to_browser_r)
        os.close(from_browser_w)
        self.w, self.r = to_browser_w, from_browser_r
        self.buf = b""
        self.next_id = 0
        self.events: list[dict[str, Any]] = []

    def send(self, method: str, params: dict[str, Any] | None = None, session: str = "") -> int:
        self.next_id += 1
        msg: dict[str, Any] = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.w, json.dumps(msg).encode() + b"\0")
        return self.next_id

    def _read_one(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BrowserError("timed out waiting for the browser")
            ready, _, _ = select.select([self.r], [], [], left)
            if ready:
                chunk = os.read(self.r, 1 << 20)
                if not chunk:
                    raise BrowserError("the browser closed its pipe")
                self.buf += chunk
        raw, _, self.buf = self.buf.partition(b"\0")
        message: dict[str, Any] = json.loads(raw)
        return message

    def call(
        self,
        method: str,
        params: dict[str, Any] | None = None,
        session: str = "",
        timeout_s: float = 30.0,
    ) -> dict[str, Any]:
        want = self.send(method, params, session)
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self._read_one(deadline)
            if msg.get("id") == want:
                if "error" in msg:
                    raise BrowserError(f"{method}: {msg['error']}")
                result: dict[str, Any] = msg.get("result", {})
                return result
            if "method" in msg:
                self.events.append(msg)

    def wait_event(self, method: str, timeout_s: float = 30.0) -> dict[str, Any]:
        for i, ev in enumerate(self.events):
            if ev["method"] == method:
                return self.events.pop(i)
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self._read_one(deadline)
            if msg.get("method") == method:
                return msg
            if "method" in msg:
                self.events.append(msg)

    def close(self) -> None:
        try:
            self.send("Browser.close")
            self.proc.wait(timeout=15)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait(timeout=15)
        finally:
            os.close(self.w)
            os.close(self.r)


def _describe(ev: dict[str, Any]) -> tuple[str, str] | None:
    """(level, text) of a console or log event worth reporting, else None."""
    p = ev.get("params", {})
    if ev["method"] == "Runtime.consoleAPICalled":
        text = " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))
        level = p.get("type", "")
        if level in ("error", "assert"):
            return "error", f"console.{level}: {text}"
        if level == "warning":
            return "warning", f"console.warn: {text}"
    elif ev["method"] == "Runtime.exceptionThrown":
        d = p.get("exceptionDetails", {})
        return (
            "error",
            f"exception: {d.get('text', '')} {d.get('exception', {}).get('description', '')}",
        )
    elif ev["method"] == "Log.entryAdded":
        e = p.get("entry", {})
        if e.get("level") in ("error", "warning"):
            return e[
                "level"
            ], f"log ({e.get('source', '')}): {e.get('text', '')} {e.get('url', '')}"
    return None


def visit(executable: str, page: Path, profile: Path, settle_s: float = 0.5) -> PageVisit:
    """Load ``page`` (a local file) and return what the browser saw."""
    pipe = _Pipe(executable, profile)
    out = PageVisit()
    try:
        target = pipe.call("Target.createTarget", {"url": "about:blank"}, timeout_s=60.0)
        attached = pipe.call(
            "Target.attachToTarget", {"targetId": target["targetId"], "flatten": True}
        )
        sid = attached["sessionId"]
        for domain in ("Page", "Runtime", "Log"):
            pipe.call(f"{domain}.enable", session=sid)
        pipe.call("Page.navigate", {"url": page.resolve().as_uri()}, session=sid)
        pipe.wait_event("Page.loadEventFired", timeout_s=60.0)
        time.sleep(settle_s)  # late console messages (image decoding is asynchronous)
        probe = pipe.call(
            "Runtime.evaluate", {"expression": _PROBE, "returnByValue": True}, session=sid
        )
        out.dom = json.loads(probe["result"]["value"])
        shot = pipe.call(
            "Page.captureScreenshot",
            {"format": "png", "captureBeyondViewport": True},
            session=sid,
            timeout_s=60.0,
        )
        out.screenshot_png = base64.b64decode(shot["data"])
        for ev in pipe.events:
            found = _describe(ev)
            if found is not None:
                (out.errors if found[0] == "error" else out.warnings).append(found[1])
    finally:
        pipe.close()
    return out
