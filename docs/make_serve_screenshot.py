"""Write docs/serve.png: a screenshot of the ``stereocalib serve`` page with the bundled example calibrated.

Run: ``python docs/make_serve_screenshot.py [--out docs/serve.png] [--width 1280 --height 1150]`` (needs the
``[demo]`` extra, i.e. gradio, and Chromium; about a minute on a few cores).

The script starts ``stereocalib serve`` on 127.0.0.1 at a free port, opens ``/?example`` (the page calibrates the
example pair on load) in headless Chromium, waits (bounded) until the parameter table and the result picture are
on the page, writes the screenshot atomically and stops Chromium and the server. Nothing but 127.0.0.1 is
contacted: the browser resolves no other host name.

A plain ``chromium --headless --screenshot`` fires before gradio has rendered, so the browser is driven through
the DevTools protocol over ``--remote-debugging-pipe`` (:class:`HeadlessChromium`: file descriptor 3 carries the
commands to the browser, 4 its replies; each message is JSON ended by a NUL byte). tests/test_serve_browser.py
loads this file and uses the same client.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import fcntl
import json
import os
import select
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

HOST = "127.0.0.1"
SERVER_START_TIMEOUT_S = 120.0
RESULT_TIMEOUT_S = 180.0

#: True once /?example has been calibrated: the table's source column says "network" and the picture in the
#: "result" panel has loaded.
RESULT_READY_JS = """
(() => {
  const text = document.body ? document.body.innerText : "";
  if (!text.includes("source") || !text.includes("network")) return false;
  const labels = [...document.querySelectorAll('[data-testid="block-label"]')];
  const label = labels.find((l) => l.textContent.trim() === "result");
  const block = label && label.closest(".block");
  const img = block && block.querySelector("img");
  return !!(img && img.complete && img.naturalWidth > 0);
})()
"""

#: Resolves after two animation frames: whatever the last change laid out has been painted.
NEXT_PAINT_JS = "new Promise((done) => requestAnimationFrame(() => requestAnimationFrame(() => done(true))))"


class ChromiumError(RuntimeError):
    """Chromium exited, or answered a DevTools command with an error."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on (now)."""
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def _tail(path: Path, limit: int = 4000) -> str:
    try:
        return path.read_text(errors="replace")[-limit:]
    except OSError:
        return ""


def _stop(proc: subprocess.Popen, timeout: float = 20.0) -> None:
    """Terminate ``proc`` (kill it if it lingers) and reap it."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout)


@contextlib.contextmanager
def serve(timeout: float = SERVER_START_TIMEOUT_S) -> Iterator[str]:
    """``stereocalib serve`` on 127.0.0.1 at a free port, in a subprocess; yields its URL once ``/config`` answers.

    Raises RuntimeError (with the server's log) when it exits or does not answer within ``timeout`` s. The server
    is stopped when the block ends.
    """
    port = free_port()
    with tempfile.TemporaryDirectory(prefix="stereocalib-serve-") as tmp:
        log_path = Path(tmp) / "serve.log"
        env = {**os.environ, "GRADIO_ANALYTICS_ENABLED": "False", "GRADIO_TEMP_DIR": tmp, "NO_PROXY": HOST}
        with open(log_path, "w") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "stereocalib", "serve", "--host", HOST, "--port", str(port)],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=env,
            )
        url = f"http://{HOST}:{port}/"
        try:
            deadline = time.monotonic() + timeout
            while True:
                if proc.poll() is not None:
                    raise RuntimeError(f"stereocalib serve exited with {proc.returncode}:\n{_tail(log_path)}")
                try:
                    with urllib.request.urlopen(url + "config", timeout=5) as r:
                        if r.status == 200:
                            break
                except OSError:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError(f"stereocalib serve did not answer within {timeout:.0f} s:\n{_tail(log_path)}")
                time.sleep(0.5)
            yield url
        finally:
            _stop(proc)


def find_chromium() -> str | None:
    """The Chromium (or Chrome) executable on PATH, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


class HeadlessChromium:
    """A headless Chromium with one page, driven over the DevTools protocol on ``--remote-debugging-pipe``.

    Use it as a context manager::

        with HeadlessChromium(width=1280, height=900) as browser:
            browser.navigate("http://127.0.0.1:7860/?example")
            browser.wait_for(RESULT_READY_JS, timeout=180)
            png = browser.screenshot()

    The viewport (and so the screenshot) is ``width`` x ``height`` CSS px at device scale 1. Host names other
    than 127.0.0.1 and localhost do not resolve, so the page can reach nothing else. Each command waits at most
    ``command_timeout`` s for its reply.
    """

    def __init__(
        self, binary: str | None = None, width: int = 1280, height: int = 900, command_timeout: float = 60.0
    ) -> None:
        self.binary = binary or find_chromium()
        if not self.binary:
            raise ChromiumError("no chromium on PATH")
        self.width, self.height = int(width), int(height)
        self.command_timeout = command_timeout
        self.proc: subprocess.Popen | None = None
        self.session: str | None = None
        self._to_browser = self._from_browser = -1
        self._buffer = b""
        self._next_id = 0
        self._tmp: tempfile.TemporaryDirectory | None = None

    # -- process ----------------------------------------------------------------------------------------------

    def start(self) -> HeadlessChromium:
        """Start the browser and attach to a fresh page of the configured size."""
        self._tmp = tempfile.TemporaryDirectory(prefix="stereocalib-chromium-")
        profile = Path(self._tmp.name) / "profile"
        self._log_path = Path(self._tmp.name) / "chromium.log"
        args = [
            self.binary,
            "--headless=new",
            "--remote-debugging-pipe",
            f"--user-data-dir={profile}",
            f"--window-size={self.width},{self.height}",
            "--hide-scrollbars",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-default-apps",
            "--disable-sync",
            "--metrics-recording-only",
            "--password-store=basic",
            "--use-mock-keychain",
            # No host name but the local ones resolves: the page can load nothing from outside this machine.
            "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1, EXCLUDE localhost",
            "--proxy-server=direct://",
            "about:blank",
        ]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            args.insert(1, "--no-sandbox")  # Chromium refuses to run as root with its sandbox
        commands_r, commands_w = os.pipe()  # we write commands, the browser reads them on fd 3
        replies_r, replies_w = os.pipe()  # the browser writes replies on fd 4, we read them

        def onto_3_and_4() -> None:  # in the child, before exec: the pipe ends become fds 3 and 4
            r = fcntl.fcntl(commands_r, fcntl.F_DUPFD, 5)  # above 4 first, so neither dup2 clobbers the other
            w = fcntl.fcntl(replies_w, fcntl.F_DUPFD, 5)
            os.dup2(r, 3)
            os.dup2(w, 4)

        try:
            with open(self._log_path, "w") as log:
                # fds 3 and 4 are open here (at worst they are the pipe ends just made), so pass_fds can keep them
                self.proc = subprocess.Popen(
                    args,
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    pass_fds=(3, 4),
                    preexec_fn=onto_3_and_4,
                )
        except BaseException:
            for fd in (commands_r, commands_w, replies_r, replies_w):
                os.close(fd)
            self._tmp.cleanup()
            raise
        os.close(commands_r)
        os.close(replies_w)
        self._to_browser, self._from_browser = commands_w, replies_r
        try:
            target = self.send("Target.createTarget", {"url": "about:blank"}, session=None)["targetId"]
            attached = self.send("Target.attachToTarget", {"targetId": target, "flatten": True}, session=None)
            self.session = attached["sessionId"]
            self.send("Page.enable")
            self.send(
                "Emulation.setDeviceMetricsOverride",
                {"width": self.width, "height": self.height, "deviceScaleFactor": 1, "mobile": False},
            )
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        """Ask the browser to quit, stop it if it does not, close the pipes and remove the profile."""
        if self.proc is not None:
            if self.proc.poll() is None:
                with contextlib.suppress(ChromiumError, OSError, TimeoutError):
                    self.send("Browser.close", session=None, timeout=10)
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    _stop(self.proc)
            self.proc = None
        for fd in (self._to_browser, self._from_browser):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._to_browser = self._from_browser = -1
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> HeadlessChromium:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- protocol ---------------------------------------------------------------------------------------------

    def _died(self, what: str) -> ChromiumError:
        code = self.proc.poll() if self.proc is not None else None
        return ChromiumError(f"chromium {what} (exit status {code}):\n{_tail(self._log_path)}")

    def _read_message(self, deadline: float) -> dict[str, Any]:
        """The browser's next message (a reply or an event); TimeoutError past ``deadline``."""
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("chromium did not answer in time")
            ready, _, _ = select.select([self._from_browser], [], [], min(left, 1.0))
            if not ready:
                if self.proc is not None and self.proc.poll() is not None:
                    raise self._died("exited")
                continue
            chunk = os.read(self._from_browser, 1 << 20)
            if not chunk:
                raise self._died("closed its DevTools pipe")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def send(self, method: str, params: dict | None = None, session: Any = True, timeout: float | None = None):
        """Send one DevTools command and return its result; events that arrive meanwhile are dropped.

        ``session``: True for the page's session, None for the browser itself.
        """
        if self._to_browser < 0:
            raise ChromiumError("chromium is not running")
        self._next_id += 1
        message: dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
        if session is True:
            session = self.session
        if session:
            message["sessionId"] = session
        data = json.dumps(message).encode() + b"\0"
        try:
            while data:
                data = data[os.write(self._to_browser, data) :]
        except BrokenPipeError:
            raise self._died("closed its DevTools pipe") from None
        deadline = time.monotonic() + (self.command_timeout if timeout is None else timeout)
        while True:
            reply = self._read_message(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise ChromiumError(f"{method}: {reply['error'].get('message', reply['error'])}")
                return reply.get("result", {})

    def navigate(self, url: str) -> None:
        """Load ``url`` in the page (returns once the navigation has started; use :meth:`wait_for`)."""
        result = self.send("Page.navigate", {"url": url})
        if result.get("errorText"):
            raise ChromiumError(f"cannot open {url}: {result['errorText']}")

    def evaluate(self, js: str, await_promise: bool = False) -> Any:
        """The value of the JavaScript expression ``js`` in the page (JSON-able values only)."""
        result = self.send("Runtime.evaluate", {"expression": js, "returnByValue": True, "awaitPromise": await_promise})
        if "exceptionDetails" in result:
            details = result["exceptionDetails"]
            text = details.get("exception", {}).get("description") or details.get("text", "exception")
            raise ChromiumError(f"JavaScript error: {text}")
        return result.get("result", {}).get("value")

    def wait_for(self, js: str, timeout: float = RESULT_TIMEOUT_S, interval: float = 0.25) -> None:
        """Poll until the JavaScript expression ``js`` is truthy; TimeoutError (with the page's text) after
        ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            with contextlib.suppress(ChromiumError):  # e.g. evaluated while the page navigates
                if self.evaluate(js):
                    return
            if time.monotonic() > deadline:
                raise TimeoutError(f"the page did not get there within {timeout:.0f} s; it shows:\n{self.text()}")
            time.sleep(interval)

    def text(self) -> str:
        """The page's visible text (``document.body.innerText``); '' when it cannot be read."""
        try:
            return self.evaluate("document.body ? document.body.innerText : ''") or ""
        except (ChromiumError, TimeoutError):
            return ""

    def screenshot(self) -> bytes:
        """A PNG of the viewport (``width`` x ``height``), taken after the next paint."""
        with contextlib.suppress(ChromiumError):
            self.evaluate(NEXT_PAINT_JS, await_promise=True)
        result = self.send("Page.captureScreenshot", {"format": "png"})
        return base64.b64decode(result["data"])


def capture(out: Path, width: int, height: int, timeout: float = RESULT_TIMEOUT_S) -> None:
    """Serve, open /?example, wait for the calibrated page, write its screenshot to ``out``."""
    from stereocalib.atomic import atomic_write_bytes

    with serve() as url, HeadlessChromium(width=width, height=height) as browser:
        browser.navigate(url + "?example")
        browser.wait_for(RESULT_READY_JS, timeout=timeout)
        png = browser.screenshot()
    atomic_write_bytes(out, png)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("serve.png"))
    ap.add_argument("--width", type=int, default=1280, help="viewport width, CSS px (default 1280)")
    ap.add_argument("--height", type=int, default=1150, help="viewport height, CSS px (default 1150: the whole table)")
    ap.add_argument("--timeout", type=float, default=RESULT_TIMEOUT_S, help="seconds to wait for the result")
    args = ap.parse_args(argv)
    if args.width <= 0 or args.height <= 0:
        ap.error("--width and --height must be positive")
    if find_chromium() is None:
        print("make_serve_screenshot: no chromium on PATH", file=sys.stderr)
        return 1
    started = time.monotonic()
    capture(args.out, args.width, args.height, timeout=args.timeout)
    print(f"wrote {args.out} ({args.width}x{args.height}) in {time.monotonic() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
