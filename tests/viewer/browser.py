"""A headless Chromium driven through the Chrome DevTools Protocol (its websocket), for the
viewer's browser test: open a page, read its text, click, press keys, take screenshots.

WebGL runs on SwiftShader (software), so the test needs no GPU and no display."""

from __future__ import annotations

import base64
import itertools
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import numpy as np
from websockets.sync.client import connect

__all__ = ["Browser", "chromium_binary"]


def chromium_binary() -> str | None:
    """The Chromium (or Chrome) on PATH, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


class Browser:
    """One headless Chromium with one page; :meth:`close` ends it."""

    def __init__(self, binary: str, width: int = 1280, height: int = 800) -> None:
        self._profile = tempfile.TemporaryDirectory()
        self._process = subprocess.Popen(
            [
                binary,
                "--headless=new",
                "--no-sandbox",
                "--use-gl=angle",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",
                "--no-first-run",
                f"--window-size={width},{height}",
                "--remote-debugging-port=0",
                f"--user-data-dir={self._profile.name}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        port_file = Path(self._profile.name) / "DevToolsActivePort"
        port = self._wait(lambda: port_file.exists() and port_file.read_text().split()[0], 30)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            pages = [t for t in json.load(r) if t["type"] == "page"]
        self._ws = connect(pages[0]["webSocketDebuggerUrl"], max_size=2**28)
        self._ids = itertools.count(1)
        self.call("Page.enable")

    def _wait(self, probe: Any, timeout_s: float) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            value = probe()
            if value:
                return value
            time.sleep(0.1)
        raise TimeoutError(f"the browser did not get there in {timeout_s} s")

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        """One DevTools command; its result (events in between are skipped)."""
        mid = next(self._ids)
        self._ws.send(json.dumps({"id": mid, "method": method, "params": params}))
        while True:
            # Generous: a software-rendered screenshot on a loaded 2-core machine takes tens of s.
            message = json.loads(self._ws.recv(timeout=300))
            if message.get("id") == mid:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})

    def evaluate(self, expression: str) -> Any:
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result["result"].get("value")

    def open(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def wait_for_text(self, text: str, timeout_s: float = 180.0) -> None:
        """Until the page's text holds ``text``."""
        probe = f"document.body !== null && document.body.innerText.includes({json.dumps(text)})"
        self._wait(lambda: self.evaluate(probe), timeout_s)

    def click_checkbox(self, label: str) -> bool:
        """Click the checkbox whose row reads ``label``; False if there is none."""
        return bool(
            self.evaluate(
                "(() => { for (const box of document.querySelectorAll('input[type=checkbox]')) {"
                " let e = box; for (let i = 0; i < 6 && e; i++) { e = e.parentElement;"
                f" if (e && e.innerText.trim() === {json.dumps(label)}) {{ box.click();"
                " return true; } } } return false; })()"
            )
        )

    def press_on(self, selector: str, key: str, code: int) -> None:
        """Focus the first element matching ``selector`` and press ``key`` (a real key event)."""
        self.evaluate(f"document.querySelector({json.dumps(selector)}).focus()")
        for kind in ("keyDown", "keyUp"):
            self.call(
                "Input.dispatchKeyEvent",
                type=kind,
                key=key,
                code=key,
                windowsVirtualKeyCode=code,
                nativeVirtualKeyCode=code,
            )

    def screenshot(self, path: Path | None = None) -> np.ndarray:
        """The page as an (h, w, 3) uint8 image (also written to ``path`` as PNG)."""
        png = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        if path is not None:
            path.write_bytes(png)
        return np.asarray(imageio.imread(png))[:, :, :3]

    def close(self) -> None:
        self._ws.close()
        self._process.terminate()
        try:
            self._process.wait(10)
        except subprocess.TimeoutExpired:
            self._process.kill()
        self._profile.cleanup()
