"""Approve -> next decision painted, in Debian Chromium, with many operators connected.

The taught two-panel job is served by ``apprentice serve`` in a process of its own;
``operators - 1`` WebSocket clients (the other operators' pages: each receives every
state) stay connected while one Chromium page approves every decision by clicks (holding the button
for irreversible steps). The page itself measures, per approval:

* ``painted_ms``: click to the frame with the next decision painted (a
  requestAnimationFrame, then a task: the frame has been handed to the compositor);
* ``http_ms``: click to the HTTP answer of the approval.

Run with WebGL on (SwiftShader, Chromium's software WebGL: there is no GPU here)
and, as the baseline of the same run, with WebGL off (the 3D view says it is
unavailable). Used by ``operator_station.py --json``.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import httpx

from apprentice.jobs.run import run_site
from apprentice.knowledge.kb import open_kb
from apprentice.server.users import UserStore
from apprentice.site.file import write_site

from builders import CHROMIUM, CHROMIUM_ARGS, sheathing_teacher, two_panel_sheathing

#: WebGL without a GPU: ANGLE on SwiftShader.
WEBGL_ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
PRIMARY = {"target": "confirm-target", "plan": "approve-plan", "choose": "approve"}


def _stats(values: list[float]) -> dict[str, float]:
    ordered = sorted(values)
    if not ordered:
        return {"median": float("nan"), "p95": float("nan"), "n": 0}
    p95 = ordered[min(len(ordered) - 1, round(0.95 * (len(ordered) - 1)))]
    return {"median": round(statistics.median(ordered), 1), "p95": round(p95, 1), "n": len(ordered)}


class Listeners:
    """``count`` other operators' pages: WebSocket clients reading every state."""

    def __init__(self, url: str, tokens: list[str]) -> None:
        self.url = url.replace("http://", "ws://") + "/ws"
        self.tokens = tokens
        self.received = 0
        self.connected = threading.Event()
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.futures: list[Any] = []
        self.done = asyncio.Event()

    async def _one(self, token: str, ready: list[int]) -> None:
        import websockets

        protocols = ["apprentice.v1", f"apprentice.token.{token}"]
        async with websockets.connect(self.url, subprotocols=protocols) as ws:  # type: ignore[arg-type]
            ready.append(1)
            if len(ready) == len(self.tokens):
                self.connected.set()

            async def read() -> None:
                async for _ in ws:
                    self.received += 1

            reading = asyncio.ensure_future(read())
            await self.done.wait()
            reading.cancel()
            with contextlib.suppress(BaseException):
                await reading

    def start(self) -> None:
        self.thread.start()
        ready: list[int] = []
        self.futures = [
            asyncio.run_coroutine_threadsafe(self._one(token, ready), self.loop)
            for token in self.tokens
        ]
        if self.tokens and not self.connected.wait(30):
            raise RuntimeError("the other operators did not connect")

    def stop(self) -> None:
        self.loop.call_soon_threadsafe(self.done.set)
        for future in self.futures:
            with contextlib.suppress(BaseException):
                future.result(timeout=5)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(timeout=5)
        self.loop.close()


def _serve(tmp: Path, port: int) -> subprocess.Popen[bytes]:
    """``apprentice serve`` in a process of its own (as on site): the taught job."""
    site, kb = tmp / "site.yaml", tmp / "kb.sqlite"
    write_site(two_panel_sheathing(), site)
    taught = open_kb(kb)
    run_site(two_panel_sheathing(), sheathing_teacher(), taught)  # every step proposed
    taught.close()
    command = [sys.executable, "-m", "apprentice.cli", "serve", str(site), "--kb", str(kb)]
    command += ["--users", str(tmp / "users.json"), "--port", str(port)]
    server = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).status_code == 200:
                return server
        except httpx.HTTPError:
            time.sleep(0.2)
    server.kill()
    raise RuntimeError("apprentice serve did not start")


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def run_once(browser_type: Any, operators: int, webgl: bool) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        users = UserStore(tmp / "users.json")
        tokens = [users.add(f"op{i}", "operator") for i in range(operators)]
        port = _free_port()
        server = _serve(tmp, port)
        url = f"http://127.0.0.1:{port}"
        listeners = Listeners(url, tokens[1:])
        args = CHROMIUM_ARGS + (WEBGL_ARGS if webgl else ["--disable-webgl"])
        browser = browser_type.launch(executable_path=CHROMIUM, args=args, headless=True)
        try:
            listeners.start()
            page = browser.new_context(viewport={"width": 1280, "height": 820}).new_page()
            page.set_default_timeout(30_000)
            page.goto(url + "/")
            page.get_by_test_id("token-input").fill(tokens[0])
            page.get_by_test_id("sign-in").click()
            page.wait_for_selector('[data-testid="connection"][data-state="live"]')
            renderer = page.evaluate(
                """() => { const gl = document.createElement('canvas').getContext('webgl2');
                    if (!gl) return null;
                    const i = gl.getExtension('WEBGL_debug_renderer_info');
                    return i ? String(gl.getParameter(i.UNMASKED_RENDERER_WEBGL)) : 'webgl2'; }"""
            )
            if webgl and renderer is None:
                raise RuntimeError("Chromium has no WebGL with " + " ".join(WEBGL_ARGS))
            if webgl:
                page.wait_for_selector('[data-testid="twin-canvas"]')
            approvals = 0
            while True:
                panel = page.get_by_test_id("decision-panel")
                page.wait_for_selector('[data-testid="decision-panel"]:not([data-kind=""])')
                kind = panel.get_attribute("data-kind") or ""
                if kind not in PRIMARY:
                    break
                shown = [
                    panel.get_attribute("data-decision-id"),
                    panel.get_attribute("data-version"),
                ]
                button = page.get_by_test_id(PRIMARY[kind])
                if button.get_attribute("data-hold") == "1":
                    button.click(delay=900)
                else:
                    button.click()
                approvals += 1
                page.wait_for_function(
                    """([id, version]) => { const p = document.querySelector(
                        '[data-testid=decision-panel]');
                        return p.dataset.decisionId !== id || p.dataset.version !== version
                            || p.dataset.kind === 'done'; }""",
                    arg=shown,
                )
                page.wait_for_timeout(50)  # let the measuring task run
            timings = page.evaluate("window.apprentice.timings.map((t) => t.ms)")
            http = page.evaluate("window.apprentice.http.map((t) => t.ms)")
            errors = page.evaluate("window.apprentice.errors || []")
        finally:
            browser.close()
            listeners.stop()
            server.terminate()
            server.wait(timeout=30)
        return {
            "webgl": renderer if webgl else None,
            "approvals": approvals,
            "painted_ms": _stats(timings),
            "http_ms": _stats(http),
            "states_received_by_the_others": listeners.received,
            "page_errors": errors,
        }


def measure(operators: int = 20) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        on = run_once(p.chromium, operators, webgl=True)
        off = run_once(p.chromium, operators, webgl=False)
    painted, base = on["painted_ms"], off["painted_ms"]
    return {
        "operators": operators,
        "painted_ms": painted,
        "http_ms": on["http_ms"],
        "painted_minus_http_p95_ms": round(painted["p95"] - on["http_ms"]["p95"], 1),
        "goal": {"painted_p95_ms": 150, "above_http_ms": 50},
        "webgl": on["webgl"],
        "approvals": on["approvals"],
        "states_received_by_the_others": on["states_received_by_the_others"],
        "baseline_webgl_off": {"painted_ms": base, "http_ms": off["http_ms"]},
        "ratio_p95_webgl_on_to_off": round(painted["p95"] / base["p95"], 2)
        if base["p95"]
        else None,
    }
