"""Headless Chromium driven over the DevTools protocol: screenshots of the viewer page.

:class:`Chromium` starts Debian's ``chromium`` (or Google Chrome) headless with
``--remote-debugging-pipe``: DevTools protocol messages are NUL-terminated JSON on the child's
file descriptors 3 (commands) and 4 (replies and events), so no WebSocket library and no port
are needed. Every network request is made to fail (a proxy on a closed local port, host names
that resolve nowhere) and recorded from the protocol's ``Network.requestWillBeSent`` events in
:attr:`Chromium.requests`, so that a caller can check that a page made none.

WebGL runs on SwiftShader, Chromium's CPU renderer (``--use-angle=swiftshader``), so no GPU is
needed. This module is used by ``eetrack view --screenshot`` and by the viewer's tests; it needs
a POSIX system (the pipes are passed as file descriptors 3 and 4).
"""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["BrowserError", "Chromium", "find_chromium"]

#: executables tried in this order by :func:`find_chromium`
CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


class BrowserError(RuntimeError):
    """Chromium could not be started, or a DevTools command failed or timed out."""


def find_chromium() -> str | None:
    """The path of a Chromium executable (``$EETRACK_CHROMIUM``, else :data:`CANDIDATES`)."""
    given = os.environ.get("EETRACK_CHROMIUM")
    if given:
        return given if Path(given).is_file() else None
    for name in CANDIDATES:
        found = shutil.which(name)
        if found:
            return found
    return None


def _flags(profile: str, width: int, height: int) -> list[str]:
    """Chromium's command line options: headless, offline, software WebGL, a fresh profile."""
    return ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-extensions", "--disable-default-apps", "--mute-audio",
            "--proxy-server=127.0.0.1:9", "--host-resolver-rules=MAP * ~NOTFOUND",
            "--allow-file-access-from-files", f"--window-size={width},{height}",
            "--hide-scrollbars", "--remote-debugging-pipe", f"--user-data-dir={profile}",
            "about:blank"]


def _as_fds_3_and_4(read_fd: int, write_fd: int) -> None:
    """In the child: ``read_fd`` as fd 3 and ``write_fd`` as fd 4 (via copies above both)."""
    import fcntl  # POSIX only, as the pipe protocol is

    high = [fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (read_fd, write_fd)]
    os.dup2(high[0], 3)
    os.dup2(high[1], 4)


class Chromium:
    """A headless Chromium with one page, driven over ``--remote-debugging-pipe``.

    Parameters
    ----------
    width, height : int
        The page's viewport, CSS pixels (= screenshot pixels).
    executable : str, optional
        Default :func:`find_chromium`.
    timeout_s : float
        Longest wait for any one reply.

    Attributes
    ----------
    requests : list of str
        The URL of every request the page made (``Network.requestWillBeSent``), the page's own
        file included.
    console : list of str
        The page's console messages and uncaught exceptions.
    """

    def __init__(self, width: int = 1280, height: int = 800, executable: str | None = None,
                 timeout_s: float = 60.0):
        executable = executable or find_chromium()
        if executable is None:
            raise BrowserError("no chromium found (apt-get install chromium, or set "
                               "EETRACK_CHROMIUM to a Chromium or Chrome executable)")
        self.timeout_s = timeout_s
        self.requests: list[str] = []
        self.console: list[str] = []
        self._profile = tempfile.mkdtemp(prefix="eetrack-chromium-")
        cmd_read, self._cmd = os.pipe()  # the child reads commands on fd 3
        self._out, out_write = os.pipe()  # and writes replies on fd 4
        try:
            self._proc = subprocess.Popen(
                [executable, *_flags(self._profile, width, height)],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                pass_fds=(3, 4), preexec_fn=lambda: _as_fds_3_and_4(cmd_read, out_write))
        except OSError as err:
            shutil.rmtree(self._profile, ignore_errors=True)
            raise BrowserError(f"{executable}: {err}") from None
        finally:
            os.close(cmd_read)
            os.close(out_write)
        self._buffer, self._next_id, self._session = b"", 0, None
        try:
            self._attach(width, height)
        except BaseException:
            self.close()
            raise

    def _attach(self, width: int, height: int) -> None:
        """Attach to the page target and enable the domains the class records."""
        targets = self.send("Target.getTargets")["targetInfos"]
        page = next(t["targetId"] for t in targets if t["type"] == "page")
        self._session = self.send("Target.attachToTarget", targetId=page,
                                  flatten=True)["sessionId"]
        for domain in ("Page", "Runtime", "Network"):
            self.send(f"{domain}.enable")
        self.send("Emulation.setDeviceMetricsOverride", width=width, height=height,
                  deviceScaleFactor=1, mobile=False)

    def _read_message(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            if time.monotonic() > deadline or self._proc.poll() is not None:
                raise BrowserError("chromium did not answer (it exited or timed out)")
            ready, _, _ = select.select([self._out], [], [], 0.5)
            if ready:
                chunk = os.read(self._out, 1 << 20)
                if not chunk:
                    raise BrowserError("chromium closed its DevTools pipe")
                self._buffer += chunk
        message, _, self._buffer = self._buffer.partition(b"\0")
        return json.loads(message)

    def _record(self, message: dict) -> None:
        method, params = message.get("method"), message.get("params", {})
        if method == "Network.requestWillBeSent":
            self.requests.append(params["request"]["url"])
        elif method == "Runtime.consoleAPICalled":
            self.console.append(" ".join(str(a.get("value", a.get("description", "")))
                                         for a in params.get("args", [])))
        elif method == "Runtime.exceptionThrown":
            details = params.get("exceptionDetails", {})
            self.console.append("exception: " + str(details.get("exception", {}).get(
                "description", details.get("text", ""))))

    def send(self, method: str, **params) -> dict:
        """One DevTools command; its result (events that arrive meanwhile are recorded)."""
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params}
        if self._session is not None and not method.startswith("Target."):
            message["sessionId"] = self._session
        os.write(self._cmd, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + self.timeout_s
        while True:
            reply = self._read_message(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise BrowserError(f"{method}: {reply['error'].get('message')}")
                return reply.get("result", {})
            self._record(reply)

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (promises are awaited)."""
        result = self.send("Runtime.evaluate", expression=expression, returnByValue=True,
                           awaitPromise=True)
        if "exceptionDetails" in result:
            raise BrowserError(f"{expression[:60]}: "
                               f"{result['exceptionDetails'].get('exception', {})}")
        return result["result"].get("value")

    def open(self, path, ready: str = "window.eetrackViewer && window.eetrackViewer.ready",
             timeout_s: float | None = None) -> None:
        """Load a local file and wait until the expression ``ready`` is true."""
        self.send("Page.navigate", url=Path(path).resolve().as_uri())
        deadline = time.monotonic() + (timeout_s or self.timeout_s)
        while not self.evaluate(f"!!({ready})"):
            failed = [m for m in self.console if m.startswith("exception: ")]
            if failed or time.monotonic() > deadline:
                raise BrowserError(f"{path}: the page did not get ready ({ready}); console: "
                                   f"{self.console[-5:]}")
            time.sleep(0.1)

    def screenshot(self) -> np.ndarray:
        """The viewport as an RGB image, shape (H, W, 3) uint8."""
        import cv2

        png = base64.b64decode(self.send("Page.captureScreenshot", format="png")["data"])
        image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        return np.ascontiguousarray(image[:, :, ::-1])

    def close(self) -> None:
        """Stop the browser and remove its profile."""
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        for fd in (self._cmd, self._out):
            try:
                os.close(fd)
            except OSError:
                pass
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
