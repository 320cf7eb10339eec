"""The operator station in Debian Chromium (Playwright): a stale approval never
executes, and a tablet / keyboard user finds every control reachable and readable.

* 50 times the decision changes between what the page rendered and the click on
  Approve: half the time the page has not heard of the change yet (its WebSocket is
  held), so only the server's version and plan-hash check stands between the click
  and the motion; half the time the page has just shown the change. No step may run,
  and the page must say so as a warning.
* On a 1024x768 touch tablet: every visible target >= 44 px (Pause and Stop larger and
  visible after scrolling), focus on the next decision's first action after each
  answer, panes keyboard-scrollable, axe-core (npm ``axe-core``, installed into
  ``.cache/npm`` by scripts/test.sh and injected into the page) with 0 serious or
  critical findings; controls disabled with a banner while the server is gone.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from apprentice.jobs.run import run_site
from apprentice.knowledge.kb import open_kb

from builders import (
    CHROMIUM,
    CHROMIUM_ARGS,
    answer_query,
    sheathing_teacher,
    start_uvicorn,
    two_panel_sheathing,
)

pytestmark = pytest.mark.browser

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
NPM = Path(os.environ.get("APPRENTICE_NPM", Path(__file__).resolve().parents[1] / ".cache/npm"))
AXE = NPM / "node_modules" / "axe-core" / "axe.min.js"
IWER = NPM / "node_modules" / "iwer" / "build" / "iwer.min.js"
TIMEOUT_MS = 15_000


def _unavailable(reason: str) -> None:
    if IN_CI:
        pytest.fail(f"{reason}; CI (CI=true) must run the browser tests", pytrace=False)
    pytest.skip(reason, allow_module_level=True)


try:
    from playwright.sync_api import Browser, Page, sync_playwright
except ImportError:  # pragma: no cover - depends on the environment
    _unavailable("the Python package playwright is not installed (pip install playwright)")

from apprentice.server.app import create_app  # noqa: E402
from apprentice.server.users import UserStore  # noqa: E402


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    if not Path(CHROMIUM).exists():
        _unavailable(f"{CHROMIUM} is missing (apt-get install chromium)")
    with sync_playwright() as p:
        launched = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            yield launched
        finally:
            launched.close()


class Station:
    """A served job (a real uvicorn) and its users' tokens."""

    def __init__(self, tmp_path: Path, taught: bool) -> None:
        self.users = UserStore(tmp_path / "users.json")
        self.tokens = {
            n: self.users.add(n, r)
            for n, r in (("alice", "operator"), ("bob", "operator"), ("sue", "supervisor"))
        }
        kb = open_kb(None)
        if taught:
            run_site(two_panel_sheathing(), sheathing_teacher(), kb)
        self.app = create_app([two_panel_sheathing()], kb, self.users)
        self.server, self.thread, self.sock = start_uvicorn(self.app, grace=1.0)
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"

    def headers(self, name: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.tokens[name]}"}

    def state(self) -> dict[str, Any]:
        r = httpx.get(f"{self.url}/api/state", headers=self.headers("bob"))
        data: dict[str, Any] = r.json()["state"]
        return data

    def answer(self, name: str, verb: str, body: dict[str, Any] | None = None) -> dict[str, Any]:
        d = self.state()["decision"]
        r = httpx.post(
            f"{self.url}/api/decisions/{d['id']}/{verb}{answer_query(d, verb)}",
            headers=self.headers(name),
            json=body,
        )
        assert r.status_code == 200, r.text
        data: dict[str, Any] = r.json()["state"]
        return data

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)
        self.sock.close()


@pytest.fixture
def station(tmp_path: Path) -> Iterator[Station]:
    served = Station(tmp_path, taught=False)
    try:
        yield served
    finally:
        served.stop()


@pytest.fixture
def taught(tmp_path: Path) -> Iterator[Station]:
    served = Station(tmp_path, taught=True)
    try:
        yield served
    finally:
        served.stop()


def _sign_in(browser: Browser, station: Station, name: str, **context: Any) -> Page:
    page = browser.new_context(**context).new_page()
    page.set_default_timeout(TIMEOUT_MS)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.errors = errors  # type: ignore[attr-defined]
    page.goto(station.url + "/")
    page.get_by_test_id("token-input").fill(station.tokens[name])
    page.get_by_test_id("sign-in").click()
    page.wait_for_selector('[data-testid="connection"][data-state="live"]')
    page.wait_for_selector('[data-testid="decision-panel"]:not([data-decision-id=""])')
    return page


def _shown(page: Page) -> tuple[str | None, str | None]:
    panel = page.get_by_test_id("decision-panel")
    return panel.get_attribute("data-decision-id"), panel.get_attribute("data-version")


def _wait_shown(page: Page, decision: int, version: int) -> None:
    page.wait_for_selector(
        f'[data-testid="decision-panel"][data-decision-id="{decision}"][data-version="{version}"]'
    )


# -- a stale approval never executes --------------------------------------------------------
def test_a_decision_changed_between_render_and_click_never_executes(
    browser: Browser, station: Station
) -> None:
    station.answer("bob", "approve")  # the target
    station.answer("bob", "demonstrate", {"choice": "Reach(material)"})
    plan = station.answer("bob", "another-plan")["decision"]  # now a plan shown before
    assert plan["kind"] == "plan" and plan["previous_plans"]
    alice = _sign_in(browser, station, "alice", viewport={"width": 1280, "height": 820})
    steps = station.state()["job"]["steps"]
    outcomes: dict[str, int] = {}
    try:
        for attempt in range(50):
            d = station.state()["decision"]
            _wait_shown(alice, d["id"], d["version"])
            alice.wait_for_selector('[data-testid="decision-panel"][data-settled="1"]')
            held = attempt % 2 == 0
            if held:  # the page does not hear of the change: only the server can refuse
                alice.evaluate(
                    """() => { const ws = window.apprentice.ws;
                        window.__deliver = ws.onmessage; ws.onmessage = () => {}; }"""
                )
            back = d["previous_plans"][0]["alternative"]
            if not held:  # the button goes down on what was rendered ...
                box = alice.get_by_test_id("approve-plan").bounding_box()
                assert box is not None
                alice.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
                alice.mouse.down()
            changed = station.answer("bob", "use-plan", {"alternative": back})["decision"]
            assert changed["id"] == d["id"] and changed["version"] == d["version"] + 1
            if held:
                alice.get_by_test_id("approve-plan").click()
            else:  # ... and comes up once the page shows the change
                _wait_shown(alice, changed["id"], changed["version"])
                alice.mouse.up()
            alice.wait_for_selector('[data-testid="message"][data-status]')
            status = alice.get_by_test_id("message").get_attribute("data-status") or ""
            outcomes[status] = outcomes.get(status, 0) + 1
            assert station.state()["job"]["steps"] == steps, f"attempt {attempt}: it ran"
            if held:
                assert status == "409", alice.get_by_test_id("message").inner_text()
                assert alice.get_by_test_id("message").get_attribute("data-kind") == "warning"
                assert (
                    "asked for another plan" in alice.get_by_test_id("message").inner_text()
                    or "went back" in alice.get_by_test_id("message").inner_text()
                )
                alice.evaluate("() => { window.apprentice.ws.onmessage = window.__deliver; }")
            else:
                assert status in ("settle", "changed"), status  # held back by the page
            _wait_shown(alice, changed["id"], changed["version"])  # re-synced
            alice.evaluate("() => { window.apprentice.changedAt = 0; }")
        assert outcomes.get("409", 0) == 25, outcomes
        print(f"\n50 stale clicks: {outcomes} (409 = refused by the server); none ran")
        # The plan now shown, approved as shown, runs.
        d = station.state()["decision"]
        _wait_shown(alice, d["id"], d["version"])
        alice.wait_for_selector('[data-testid="decision-panel"][data-settled="1"]')
        alice.get_by_test_id("approve-plan").click()
        alice.wait_for_selector(
            f'[data-testid="decision-panel"]:not([data-decision-id="{d["id"]}"])'
        )
        assert station.state()["job"]["steps"] == steps + 1
        assert alice.errors == []  # type: ignore[attr-defined]
    finally:
        alice.context.close()


# -- tablet, keyboard, accessibility ------------------------------------------------------
def _axe(page: Page, where: str) -> list[str]:
    result: dict[str, Any] = page.evaluate(
        """async () => {
            const r = await axe.run(document, {resultTypes: ['violations']});
            return r.violations.filter((v) => v.impact === 'serious' || v.impact === 'critical')
                .map((v) => `${v.id} (${v.impact}): ${v.nodes.map((n) => n.target).join(' ')}`);
        }"""
    )
    return [f"{where}: {line}" for line in result]


SMALL_TARGETS = """() => [...document.querySelectorAll('button, select, input, summary')]
    .filter((e) => e.offsetParent !== null && !e.closest('[hidden]'))
    .map((e) => { const r = e.getBoundingClientRect();
        const box = e.type === 'checkbox' ? e.closest('label').getBoundingClientRect() : r;
        return {id: e.id || e.dataset.testid || e.tagName, w: box.width, h: box.height}; })
    .filter((b) => b.w < 44 || b.h < 44)"""

PRIMARY = {"target": "confirm-target", "plan": "approve-plan", "choose": "approve"}


def test_tablet_keyboard_and_axe(browser: Browser, taught: Station) -> None:
    if not AXE.exists():
        _unavailable(f"{AXE} is missing (scripts/test.sh installs npm axe-core into .cache/npm)")
    alice = _sign_in(
        browser,
        taught,
        "alice",
        viewport={"width": 1024, "height": 768},
        has_touch=True,
        bypass_csp=True,  # axe is injected as a script tag
    )
    try:
        alice.add_script_tag(path=str(AXE))
        findings = _axe(alice, "target")
        assert alice.evaluate("document.querySelectorAll('h1').length") >= 1
        assert alice.evaluate("!!document.querySelector('main')")
        small = alice.evaluate(SMALL_TARGETS)
        assert small == [], small
        for halt in ("pause", "stop"):
            box = alice.get_by_test_id(halt).bounding_box()
            assert box is not None and box["height"] >= 52 and box["width"] >= 88, (halt, box)

        # Six answers by keyboard: focus is on the next decision's first action each time.
        for _ in range(6):
            panel = alice.get_by_test_id("decision-panel")
            decision, version = _shown(alice)
            kind = panel.get_attribute("data-kind") or ""
            alice.wait_for_selector('[data-testid="decision-panel"][data-settled="1"]')
            focused = alice.evaluate("document.activeElement.dataset.testid")
            assert focused == PRIMARY[kind], (kind, focused)
            primary = alice.get_by_test_id(PRIMARY[kind])
            if primary.get_attribute("data-hold") == "1":
                alice.keyboard.down("a")
                alice.wait_for_timeout(900)
                alice.keyboard.up("a")
            else:
                alice.keyboard.press("a")
            alice.wait_for_function(
                """([id, version]) => { const p = document.querySelector(
                    '[data-testid=decision-panel]');
                    return p.dataset.decisionId !== id || p.dataset.version !== version; }""",
                arg=[decision, version],
            )
            alice.wait_for_function(
                "(ids) => ids.includes(document.activeElement.dataset.testid)",
                arg=list(PRIMARY.values()),
            )
        # A learned proposal that moves an arm offers another plan (P), focus stays on it.
        d = taught.state()["decision"]
        while not (
            d["kind"] == "choose"
            and "another_plan" in d["verbs"]
            and d["proposal"]["primitive"].startswith("Reach")  # a move with alternatives
        ):
            d = taught.answer(
                "bob", "approve-with-plan" if "approve_with_plan" in d["verbs"] else "approve"
            )["decision"]
        _wait_shown(alice, d["id"], d["version"])
        alice.wait_for_selector('[data-testid="another-plan-proposal"]:visible')
        findings += _axe(alice, "proposal")
        alice.wait_for_selector('[data-testid="decision-panel"][data-settled="1"]')
        alice.keyboard.press("p")
        _wait_shown(alice, d["id"], d["version"] + 1)
        assert (
            taught.state()["decision"]["proposal"]["plan"]["hash"] != d["proposal"]["plan"]["hash"]
        )
        alice.wait_for_function("document.activeElement.dataset.testid === 'approve'")
        findings += _axe(alice, "another plan")

        # Panes: reachable by Tab and scrollable by keys; each tab passes axe.
        for tab in ("log", "metrics", "knowledge", "actions", "playback"):
            alice.get_by_test_id(f"tab-{tab}").click()
            alice.wait_for_timeout(100)
            findings += _axe(alice, f"tab {tab}")
        scrollables = alice.evaluate(
            """() => [...document.querySelectorAll('.scroll, .actions, [role=tabpanel]')]
                .filter((e) => e.tabIndex < 0).map((e) => e.id || e.className)"""
        )
        assert scrollables == [], scrollables
        alice.evaluate("window.scrollTo(0, document.body.scrollHeight)")
        box = alice.get_by_test_id("stop").bounding_box()
        assert box is not None and 0 <= box["y"] < 768, box  # Stop stays on screen
        small = alice.evaluate(SMALL_TARGETS)
        assert small == [], small
        assert findings == [], "\n".join(findings)

        # The server goes away: a banner, and nothing on the decision can be pressed.
        taught.stop()
        alice.wait_for_selector('[data-testid="offline-banner"]:visible', timeout=30_000)
        assert alice.get_by_test_id("approve").is_disabled()
        assert alice.get_by_test_id("choice-select").is_disabled()
        assert alice.get_by_test_id("stop").is_enabled()
        assert alice.errors == []  # type: ignore[attr-defined]
    finally:
        alice.context.close()


# -- playback -------------------------------------------------------------------------------
def test_playback_scrubs_a_recorded_job(browser: Browser, taught: Station) -> None:
    alice = _sign_in(browser, taught, "alice", viewport={"width": 1280, "height": 820})
    try:
        alice.wait_for_selector('[data-testid="twin-canvas"]')  # the page asked for the cell
        for _ in range(10):
            d = taught.state()["decision"]
            taught.answer(
                "bob", "approve-with-plan" if "approve_with_plan" in d["verbs"] else "approve"
            )
        recorded = httpx.get(f"{taught.url}/api/playback", headers=taught.headers("bob")).json()
        entries = recorded["entries"]
        motions = [i for i, e in enumerate(entries) if e["kind"] == "motion"]
        assert motions and any(e["kind"] == "joint_state" for e in entries)
        alice.get_by_test_id("tab-playback").click()
        timeline = alice.get_by_test_id("timeline")
        alice.wait_for_function(
            "(n) => Number(document.querySelector('[data-testid=timeline]').max) === n - 1",
            arg=len(entries),
        )
        now = alice.get_by_test_id("playback-now")
        # Scrub by keyboard: Home is the first thing recorded, End the last.
        timeline.focus()
        alice.keyboard.press("Home")
        assert now.get_attribute("data-seq") == str(entries[0]["seq"])
        assert now.inner_text().startswith(f"1 of {len(entries)}")
        alice.keyboard.press("End")
        assert now.get_attribute("data-seq") == str(entries[-1]["seq"])
        # Back to the first motion: what ran, on which arm, and the joints against limits.
        alice.keyboard.press("Home")
        for _ in range(motions[0]):
            alice.keyboard.press("ArrowRight")
        first = entries[motions[0]]
        assert now.get_attribute("data-kind") == "motion"
        assert first["primitive"] in now.inner_text() and first["device"] in now.inner_text()
        rows = alice.get_by_test_id("joint-row")
        assert rows.count() > 0
        joint_states = [e for e in entries[: motions[0] + 1] if e["kind"] == "joint_state"]
        if joint_states:  # the joints shown are the last recorded up to that moment
            shown = joint_states[-1]["devices"]
            assert rows.count() == sum(len(q) for q in shown.values())
        for i in range(rows.count()):
            cells = rows.nth(i).locator("td").all_inner_texts()
            value, low, high = (float(cells[k]) for k in (2, 3, 4))
            assert low - 1e-3 <= value <= high + 1e-3, cells
        # The download is the same recording, as MCAP.
        with alice.expect_download() as download:
            alice.get_by_test_id("playback-download").click()
        path = download.value.path()
        assert path is not None and Path(path).read_bytes()[:8] == b"\x89MCAP0\r\n"
        assert alice.errors == []  # type: ignore[attr-defined]
    finally:
        alice.context.close()


# -- the immersive view (WebXR, emulated by iwer) -------------------------------------------
def _trigger(page: Page, hand: str) -> None:
    """Pull and release a controller's trigger (a WebXR select) on the emulated headset."""
    page.evaluate(f"() => window.__xr.controllers.{hand}.updateButtonValue('trigger', 1)")
    page.wait_for_timeout(150)
    page.evaluate(f"() => window.__xr.controllers.{hand}.updateButtonValue('trigger', 0)")


def test_immersive_view_starts_under_iwer_and_the_controllers_answer(
    browser: Browser, taught: Station
) -> None:
    if not IWER.exists():
        _unavailable(f"{IWER} is missing (scripts/test.sh installs npm iwer into .cache/npm)")
    context = browser.new_context(viewport={"width": 1280, "height": 820})
    context.add_init_script(path=str(IWER))
    context.add_init_script(
        script="""window.__xr = new IWER.XRDevice(IWER.metaQuest3);
            window.__xr.installRuntime({forceInstall: true});"""
    )
    page = context.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto(taught.url + "/")
        page.get_by_test_id("token-input").fill(taught.tokens["alice"])
        page.get_by_test_id("sign-in").click()
        page.wait_for_selector('[data-testid="connection"][data-state="live"]')
        page.wait_for_selector('[data-testid="twin-canvas"]')
        page.get_by_test_id("enter-xr").click()
        page.wait_for_selector('body[data-xr="immersive"]')
        page.wait_for_function("() => window.apprentice.twin.xrFrames > 5")  # frames drawn
        assert page.evaluate("() => window.apprentice.twin.renderer.xr.isPresenting")
        d = taught.state()["decision"]
        assert d["kind"] == "target"
        _trigger(page, "right")  # approve: the target
        _wait_shown(page, d["id"] + 1, 0)
        d = taught.state()["decision"]
        assert d["kind"] == "choose" and d["proposal"]["plan"]
        page.wait_for_selector('[data-testid="decision-panel"][data-settled="1"]')
        _trigger(page, "left")  # no: another plan for the proposal
        _wait_shown(page, d["id"], d["version"] + 1)
        now = taught.state()["decision"]
        assert now["proposal"]["plan"]["hash"] != d["proposal"]["plan"]["hash"]
        steps = taught.state()["job"]["steps"]
        _trigger(page, "right")  # approve the proposal with the plan now shown
        page.wait_for_function(
            "(id) => document.querySelector('[data-testid=decision-panel]').dataset.decisionId"
            " !== String(id)",
            arg=d["id"],
        )
        assert taught.state()["job"]["steps"] == steps + 1
        assert page.evaluate("() => window.apprentice.xrSelects") == 3
        # The headset ends the session (its own menu: iwer's view covers the page).
        page.evaluate("() => window.apprentice.twin.xrSession.end()")
        page.wait_for_selector('body[data-xr=""]')
        assert not page.evaluate("() => window.apprentice.twin.renderer.xr.isPresenting")
        assert errors == [], errors
    finally:
        context.close()
