"""The operator app in Debian Chromium, driven by Playwright.

An operator teaches the first panel of a two-panel sheathing job by clicks only,
then approves the robot's proposals for the second; a second operator on a
tablet-sized browser sees every decision and takes some; a viewer's approval is
refused. The counts on the page must equal the simulated co-worker's. The round
trip from clicking Approve to the next decision on screen is printed, never
asserted. Screenshots go to ``artifacts/screenshots/``.
"""

from __future__ import annotations

import os
import socket
import statistics
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from apprentice.jobs.run import run_site
from apprentice.knowledge.kb import open_kb
from apprentice.sequencing.session import Session
from apprentice.sequencing.teacher import SimulatedCoworker, Teacher
from apprentice.site.model import Site
from apprentice.twin import make_twin

from builders import (
    CHROMIUM,
    CHROMIUM_ARGS,
    serve_in_thread,
    sheathing_teacher,
    start_uvicorn,
    two_panel_sheathing,
)

pytestmark = pytest.mark.browser

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
SCREENSHOTS = Path(__file__).resolve().parents[1] / "artifacts" / "screenshots"
TIMEOUT_MS = 15_000
HOLD_MS = 900  # the page confirms an irreversible step after 700 ms held


def _unavailable(reason: str) -> None:
    if IN_CI:
        pytest.fail(
            f"{reason}; CI (CI=true) must run the browser tests: install it in .ci/run",
            pytrace=False,
        )
    pytest.skip(reason, allow_module_level=True)


try:
    from playwright.sync_api import Browser, BrowserContext, Page, sync_playwright
except ImportError:  # pragma: no cover - depends on the environment
    _unavailable("the Python package playwright is not installed (pip install playwright)")


from apprentice.server.app import create_app  # noqa: E402
from apprentice.server.users import UserStore  # noqa: E402

#: JavaScript errors per page (a page must end the test without any).
PAGE_ERRORS: dict[int, list[str]] = {}


# -- the job: tests/builders.py (two_panel_sheathing, sheathing_teacher) -----------
@dataclass(frozen=True)
class Step:
    """One decision as the simulated co-worker takes it: what the page must show and do."""

    id: int
    kind: str
    workpiece: str
    proposal: str | None
    verb: str  # approve | demonstrate | reject
    choice: str | None


def coworker_script(site: Site, teacher: Teacher) -> list[Step]:
    """The simulated co-worker's decisions on a session that asks to confirm targets."""
    session = Session(site, open_kb(None), make_twin("kinematic"), confirm_targets=True)
    coworker = SimulatedCoworker(teacher).attach(session)
    session.setup()
    steps: list[Step] = []
    while (d := session.pending) is not None:
        proposal = d.proposal.action if d.proposal else None
        if d.kind in ("target", "plan"):
            steps.append(Step(d.id, d.kind, d.workpiece, None, "approve", None))
        else:
            choice = coworker.next_step(d)
            verb = (
                "demonstrate" if proposal is None else "approve" if proposal == choice else "reject"
            )
            steps.append(Step(d.id, d.kind, d.workpiece, proposal, verb, choice))
        coworker.respond(d)
    return steps


# -- the server ------------------------------------------------------------------------
@dataclass
class Served:
    url: str
    tokens: dict[str, str]


@pytest.fixture
def served(tmp_path: Path) -> Iterator[Served]:
    users = UserStore(tmp_path / "users.json")
    tokens = {
        name: users.add(name, role)
        for name, role in (("alice", "operator"), ("bob", "operator"), ("val", "viewer"))
    }
    app = create_app([two_panel_sheathing()], open_kb(tmp_path / "kb.sqlite"), users)
    with serve_in_thread(app) as port:
        yield Served(f"http://127.0.0.1:{port}", tokens)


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


def _shot(page: Page, name: str) -> None:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOTS / f"{name}.png"))


def _sign_in(browser: Browser, served: Served, name: str, **context: Any) -> Page:
    page = browser.new_context(**context).new_page()
    page.set_default_timeout(TIMEOUT_MS)
    errors = PAGE_ERRORS.setdefault(id(page), [])
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(served.url + "/")
    page.get_by_test_id("token-input").fill(served.tokens[name])
    page.get_by_test_id("sign-in").click()
    page.wait_for_selector('[data-testid="connection"][data-state="live"]')
    page.wait_for_selector(
        '[data-testid="decision-panel"][data-decision-id]:not([data-decision-id=""])'
    )
    return page


def _panel(page: Page, decision: int, kind: str, version: int | None = None) -> None:
    at = "" if version is None else f'[data-version="{version}"]'
    page.wait_for_selector(
        f'[data-testid="decision-panel"][data-decision-id="{decision}"][data-kind="{kind}"]{at}'
    )


#: Actions by the operator (a click, a pick in a list, a key, a hold), per page.
ACTIONS: dict[int, int] = {}


def _count(page: Page, n: int = 1) -> None:
    ACTIONS[id(page)] = ACTIONS.get(id(page), 0) + n


def _hold(page: Page, test_id: str) -> None:
    """Hold-to-confirm: press, keep holding past the confirmation time, release."""
    page.get_by_test_id(test_id).click(delay=HOLD_MS)


#: Why a page holds a click back on purpose (it says so in the message line).
HELD_BACK = ("settle", "changed")


def _press(page: Page, test_id: str) -> None:
    """Press as a person does: if the page holds the click back (the decision just
    changed under the pointer), look at the panel again until it has settled and press
    again. The page must answer every press: with the next decision or a reason."""
    panel = page.get_by_test_id("decision-panel")
    shown = (panel.get_attribute("data-decision-id"), panel.get_attribute("data-version"))
    for _ in range(5):
        button = page.get_by_test_id(test_id)
        if button.get_attribute("data-hold") == "1":
            _hold(page, test_id)
        else:
            button.click()
        _count(page)
        page.wait_for_function(
            """([id, version, held]) => {
                const p = document.querySelector('[data-testid=decision-panel]');
                const m = document.querySelector('[data-testid=message]');
                return p.dataset.decisionId !== id || p.dataset.version !== version
                    || m.dataset.status !== undefined;
            }""",
            arg=[shown[0], shown[1]],
        )
        status = page.get_by_test_id("message").get_attribute("data-status")
        now = (panel.get_attribute("data-decision-id"), panel.get_attribute("data-version"))
        if status not in HELD_BACK:
            if now == shown:
                message = page.get_by_test_id("message").inner_text()
                raise AssertionError(f"{test_id} on {shown} refused ({status}): {message}")
            return
        assert page.get_by_test_id("message").inner_text(), "a held-back click says why"
        # Look again: the same decision, settled (nothing changed under the pointer).
        page.wait_for_selector('[data-testid="decision-panel"][data-settled="1"]')
        if now != shown:
            raise AssertionError(f"the decision changed under {test_id}: {shown} is gone")
    raise AssertionError(f"{test_id} was held back five times")


def _take(page: Page, step: Step) -> bool:
    """Answer one decision by clicks, after checking the page shows what is expected.

    Returns True when the plan that follows was approved with it (one confirmation).
    """
    _panel(page, step.id, step.kind)
    if step.kind == "target":
        assert page.get_by_test_id("target-name").inner_text() == step.workpiece
        _press(page, "confirm-target")
    elif step.kind == "plan":
        _press(page, "approve-plan")
    elif step.proposal is None:
        page.get_by_test_id("choice-select").select_option(step.choice)
        _count(page)
        _press(page, "demonstrate")
    else:
        assert page.get_by_test_id("proposal-primitive").inner_text() == step.proposal
        if step.verb == "approve":
            with_plan = page.get_by_test_id("approve").get_attribute("data-verb")
            _press(page, "approve")
            return with_plan == "approve_with_plan"
        page.get_by_test_id("choice-select").select_option(step.choice)
        _count(page)
        _press(page, "choose")
    return False


def _old_clicks(steps: list[Step]) -> int:
    """The clicks the page needed before proposal and plan were one confirmation."""
    return sum(1 if s.kind in ("target", "plan") or s.verb == "approve" else 2 for s in steps)


def _run(
    page: Page,
    steps: list[Step],
    follow: Page | None = None,
    before: Callable[[Step], None] | None = None,
) -> None:
    """Take ``steps`` in order, skipping the plans confirmed with their proposal."""
    kinds = {s.id: s.kind for s in steps}
    skip = False
    for step in steps:
        if skip:
            skip = False
            continue
        if before is not None:
            before(step)
        skip = _take(page, step) and kinds.get(step.id + 1) == "plan"
        if follow is not None:
            nxt = step.id + (2 if skip else 1)
            if nxt in kinds:
                _panel(follow, nxt, kinds[nxt])


def _fetch(page: Page, token: str, path: str) -> dict[str, Any]:
    result: dict[str, Any] = page.evaluate(
        """async ([token, path]) => {
            const headers = {Authorization: `Bearer ${token}`};
            const r = await fetch(path, {method: "POST", headers});
            return {status: r.status, body: await r.json()};
        }""",
        [token, path],
    )
    return result


def test_sign_in_refuses_a_wrong_token(browser: Browser, served: Served) -> None:
    page = browser.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    page.goto(served.url + "/")
    page.get_by_test_id("token-input").fill("ap_0123456789abcdef_" + "x" * 43)
    page.get_by_test_id("sign-in").click()
    page.wait_for_selector('[data-testid="login-error"]:has-text("not valid")')
    assert page.get_by_test_id("decision-panel").is_hidden()
    page.close()


def test_teach_first_panel_by_clicks_then_approve_the_second(
    browser: Browser, served: Served, capsys: pytest.CaptureFixture[str]
) -> None:
    site, teacher = two_panel_sheathing(), sheathing_teacher()
    script = coworker_script(site, teacher)
    expected = run_site(site, teacher, open_kb(None)).report()
    first = [s for s in script if s.workpiece == "panel-1"]
    second = [s for s in script if s.workpiece == "panel-2"]
    assert first[0].kind == "target" and second[0].kind == "target"
    assert all(s.verb == "approve" for s in second), "panel 2 should need no teaching"

    alice = _sign_in(browser, served, "alice", viewport={"width": 1280, "height": 820})
    bob = _sign_in(browser, served, "bob", viewport={"width": 1024, "height": 768}, has_touch=True)
    val = _sign_in(browser, served, "val", viewport={"width": 1280, "height": 820})
    try:
        _teach_and_approve(served, script, expected, alice, bob, val, capsys)
    finally:
        for page in (alice, bob, val):
            context: BrowserContext = page.context
            context.close()


def _teach_and_approve(
    served: Served,
    script: list[Step],
    expected: dict[str, Any],
    alice: Page,
    bob: Page,
    val: Page,
    capsys: pytest.CaptureFixture[str],
) -> None:
    first = [s for s in script if s.workpiece == "panel-1"]
    second = [s for s in script if s.workpiece == "panel-2"]
    _shot(alice, "01-target-confirmation")

    # -- panel 1: taught by clicks; bob's tablet follows every decision ----------------
    shots = {"demonstrate": False, "plan": False}

    def screenshots(step: Step) -> None:
        if step.kind == "choose" and step.proposal is None and not shots["demonstrate"]:
            _panel(alice, step.id, "choose")
            alice.get_by_test_id("choice-select").select_option(step.choice)
            alice.wait_for_selector('[data-testid="material-select"]')
            _shot(alice, "02-demonstration-with-material-prompt")
            shots["demonstrate"] = True
        if step.kind == "plan" and not shots.get("hold") and step.id > 2:
            _panel(alice, step.id, "plan")
            if alice.get_by_test_id("approve-plan").get_attribute("data-hold") == "1":
                # An irreversible step: a plain click does nothing but say how to confirm.
                alice.get_by_test_id("approve-plan").click()
                alice.wait_for_selector('[data-testid="message"]:has-text("Hold the button")')
                _panel(alice, step.id, "plan")
                shots["hold"] = True
        if step.kind == "plan" and not shots["plan"]:
            _panel(alice, step.id, "plan")
            alice.wait_for_timeout(400)
            _shot(alice, "03-plan-preview")
            shots["plan"] = True

    _run(alice, first, follow=bob, before=screenshots)
    panel_one = ACTIONS.get(id(alice), 0)
    assert panel_one <= _old_clicks(first) <= 54, (panel_one, _old_clicks(first))

    # A stale approval from bob's browser is a conflict that names who took it.
    conflict = _fetch(bob, served.tokens["bob"], f"/api/decisions/{first[-1].id}/approve?version=0")
    assert conflict["status"] == 409
    assert f"decision {first[-1].id} was already taken by alice" in conflict["body"]["detail"]

    # -- panel 2: bob confirms the target; alice sees it -------------------------------
    _take(bob, second[0])
    _panel(alice, second[1].id, second[1].kind)
    alice.wait_for_selector('[data-testid="message"]:has-text("bob took the last decision")')
    assert alice.get_by_test_id("proposal-primitive").inner_text() == second[1].proposal
    # The proposal comes with its plan, in plain words, the evidence under "details".
    assert alice.get_by_test_id("approve").get_attribute("data-verb") == "approve_with_plan"
    assert "Next: " in alice.get_by_test_id("decision-title").inner_text()
    assert "taught" in alice.get_by_test_id("decision-where").inner_text()
    alice.wait_for_timeout(300)
    _shot(alice, "04-proposal-with-plan")
    _shot(bob, "05-tablet-second-operator")

    # The viewer sees the same decision; its Approve is disabled, and forced, refused.
    _panel(val, second[1].id, "choose")
    assert val.get_by_test_id("approve").is_disabled()
    assert val.get_by_test_id("viewer-note").is_visible()
    val.evaluate("document.querySelector('[data-testid=approve]').disabled = false")
    val.get_by_test_id("approve").click(force=True)
    val.wait_for_selector('[data-testid="message"]:has-text("viewers cannot act")')
    _shot(val, "06-viewer-refused")
    refused = _fetch(val, served.tokens["val"], f"/api/decisions/{second[1].id}/approve?version=0")
    assert refused["status"] == 403
    _panel(alice, second[1].id, "choose")  # nothing moved on

    # Every learned step of panel 2 is one action per decision shown.
    before = ACTIONS.get(id(alice), 0)
    _run(alice, second[1:])
    shown = ACTIONS.get(id(alice), 0) - before
    plans_with_proposal = sum(
        1 for a, b in zip(second[1:], second[2:], strict=False) if b.kind == "plan"
    )
    assert shown == len(second) - 1 - plans_with_proposal, shown
    with capsys.disabled():
        print(
            f"\n[operator app] panel 1 taught in {panel_one} actions (before this page: "
            f"{_old_clicks(first)}); panel 2: {shown + 1} actions for {len(second)} decisions "
            f"({plans_with_proposal} plans confirmed with their proposal)",
            file=sys.stderr,
        )
    alice.wait_for_selector('[data-testid="job-done"]:visible')
    val.wait_for_selector('[data-testid="job-done"]:visible')

    # -- the counts on the page equal the simulated co-worker's ------------------------------
    alice.get_by_test_id("tab-metrics").click()
    total = expected["total"]
    for key in ("steps", "demonstrated", "learned", "default", "rejected"):
        assert alice.get_by_test_id(f"count-{key}").inner_text() == str(total[key]), key
        assert bob.get_by_test_id(f"count-{key}").inner_text() == str(total[key]), key
    bars = alice.locator('[data-testid="metrics-chart"] rect[data-workpiece="panel-2"]')
    assert bars.count() == 3
    _shot(alice, "07-metrics")
    alice.get_by_test_id("tab-knowledge").click()
    alice.wait_for_selector('[data-testid="kb-coworkers"] td:has-text("alice")')
    assert alice.locator('[data-testid="forget"]').count() == 0  # operators cannot forget
    _shot(alice, "08-knowledge")
    # The camera presets and hover labels work on the finished cell.
    for preset in ("work", "tool", "cell", "reset"):
        alice.get_by_test_id(f"view-{preset}").click()
    box = alice.get_by_test_id("twin-canvas").bounding_box()
    assert box is not None
    for fx, fy in ((0.5, 0.5), (0.4, 0.6), (0.6, 0.4), (0.3, 0.5)):
        alice.mouse.move(box["x"] + fx * box["width"], box["y"] + fy * box["height"])
        alice.wait_for_timeout(120)
        if alice.get_by_test_id("hover-label").is_visible():
            break
    assert alice.get_by_test_id("hover-label").is_visible()
    alice.get_by_test_id("tab-log").click()
    log = alice.get_by_test_id("step-log")
    assert log.locator("tbody tr").count() == total["steps"]
    alice.get_by_test_id("tab-actions").click()
    activity = alice.get_by_test_id("actions")
    assert activity.locator('li:not(.refused):has-text("bob (operator) approve")').count() == 1
    assert activity.locator('li.refused:has-text("bob (operator) approve")').count() == 1
    assert activity.locator('li:has-text("val (viewer)")').count() >= 1
    assert alice.get_by_test_id("log-total").inner_text() == str(total["steps"])
    _shot(alice, "09-finished")
    for page in (alice, bob, val):
        assert PAGE_ERRORS.get(id(page)) == [], PAGE_ERRORS.get(id(page))

    # -- round trip: click Approve -> the next decision on screen ------------------------------
    timings = alice.evaluate("window.apprentice.timings")
    approvals = [t["ms"] for t in timings if t["verb"] in ("approve", "approve_with_plan")]
    assert len(approvals) >= len(second) // 2 - 3
    median = statistics.median(approvals)
    http = [
        t["ms"]
        for t in alice.evaluate("window.apprentice.http")
        if t["verb"] in ("approve", "approve_with_plan")
    ]
    http_median = statistics.median(http) if http else float("nan")
    p90 = sorted(approvals)[int(0.9 * (len(approvals) - 1))]
    with capsys.disabled():
        print(
            f"\n[operator app] Approve -> next decision on screen: median {median:.1f} ms, "
            f"p90 {p90:.1f} ms, max {max(approvals):.1f} ms over {len(approvals)} approvals "
            f"(target <= 100 ms on loopback; the HTTP answer alone: median {http_median:.1f} ms)",
            file=sys.stderr,
        )


# -- the operator station: safety, keyboard, accessibility, re-sync -----------------------
def _serve(app: Any, port: int = 0) -> tuple[Any, threading.Thread, socket.socket]:
    return start_uvicorn(app, port, grace=1.0)


def test_keyboard_race_pause_and_resync_after_a_restart(browser: Browser, tmp_path: Path) -> None:
    users = UserStore(tmp_path / "users.json")
    tokens = {
        n: users.add(n, r)
        for n, r in (("alice", "operator"), ("bob", "operator"), ("sue", "supervisor"))
    }
    site = two_panel_sheathing()
    server, thread, sock = _serve(create_app([site], open_kb(None), users))
    port = sock.getsockname()[1]
    served = Served(f"http://127.0.0.1:{port}", tokens)
    alice = _sign_in(browser, served, "alice", viewport={"width": 1280, "height": 820})
    bob = _sign_in(browser, served, "bob", viewport={"width": 1024, "height": 768})
    sue = _sign_in(browser, served, "sue", viewport={"width": 1280, "height": 820})
    try:
        # Accessibility: tab roles, named canvas, labels, a live region, focus on the action.
        assert alice.locator('[role="tablist"] [role="tab"]').count() == 5
        assert alice.locator('[role="tabpanel"]').count() == 5
        alice.wait_for_selector('[data-testid="twin-canvas"][aria-label*="Cell of"]')
        unlabeled = alice.evaluate(
            """() => [...document.querySelectorAll('#main input, #main select')]
                .filter((e) => !e.labels || e.labels.length === 0).map((e) => e.id)"""
        )
        assert unlabeled == [], unlabeled
        assert alice.get_by_test_id("announce").get_attribute("aria-live") == "polite"
        _panel(alice, 1, "target")
        assert alice.evaluate("document.activeElement.dataset.testid") == "confirm-target"
        assert "A" in alice.get_by_test_id("confirm-target").inner_text()
        alice.keyboard.press("a")  # the shortcut confirms the target
        _panel(alice, 2, "choose")
        alice.wait_for_selector('[data-testid="announce"]:has-text("Next:")')
        choices = alice.get_by_test_id("choice-select")
        assert choices.locator('option[value="Grasp"]').is_disabled()
        assert "not at" in choices.locator('option[value="Grasp"]').inner_text()
        alice.get_by_test_id("show-all").check()
        assert not choices.locator('option[value="Grasp"]').is_disabled()
        choices.select_option("Reach(material)")
        alice.get_by_test_id("demonstrate").click()
        _panel(alice, 3, "plan")
        _panel(bob, 3, "plan")

        # Two operators race: bob asks for another plan; alice's click on the plan she
        # saw (decision 3) is refused and she is told what changed.
        shown = alice.get_by_test_id("decision-panel").get_attribute("data-version")
        assert shown == "0"
        alice.evaluate("window.apprentice.ws.close = () => {}")  # (keep the socket)
        refused = alice.evaluate(
            """async ([token]) => {
                await fetch('/api/decisions/3/another-plan', {method: 'POST',
                    headers: {Authorization: `Bearer ${token}`, 'If-Match': '"0"'}});
                const own = localStorage.getItem('apprentice.token');
                const r = await fetch('/api/decisions/3/approve?version=0', {method: 'POST',
                    headers: {Authorization: `Bearer ${own}`}});
                return {status: r.status, body: await r.json()};
            }""",
            [tokens["bob"]],
        )
        assert refused["status"] == 409 and refused["body"]["changed"]["what"] == (
            "bob asked for another plan"
        )
        _panel(alice, 3, "plan", version=1)  # the same decision, its next version
        alice.wait_for_selector('[data-testid="plan-compare"]:visible')
        assert alice.locator('[data-testid="plan-compare"] tbody tr').count() == 2
        # A click right after someone else changed the decision is held back.
        # (the change is dated in the future: a loaded CPU must not let the guard expire)
        alice.evaluate("window.apprentice.changedAt = performance.now() + 5000")
        alice.get_by_test_id("approve-plan").click()
        alice.wait_for_selector('[data-testid="message"][data-status="settle"]')
        alice.evaluate("window.apprentice.changedAt = 0")
        _panel(alice, 3, "plan", version=1)
        alice.wait_for_timeout(600)
        _shot(alice, "10-another-plan-side-by-side")

        # Pause: approvals refused, a banner everywhere, until a supervisor resumes.
        bob.get_by_test_id("pause").click()
        for page in (alice, bob, sue):
            page.wait_for_selector('[data-testid="halt-banner"]:visible')
        assert alice.get_by_test_id("approve-plan").is_disabled()
        assert alice.get_by_test_id("resume").is_hidden()
        _shot(sue, "11-paused-banner")
        sue.get_by_test_id("resume").click()
        alice.wait_for_selector('[data-testid="halt-banner"]', state="hidden")
        alice.keyboard.press("p")  # P: another plan
        _panel(alice, 3, "plan", version=2)
        alice.get_by_test_id("use-plan").click()  # back to the one before, side by side
        _panel(alice, 3, "plan", version=3)
        assert "alternative 1" in alice.get_by_test_id("plan-summary").inner_text()
        alice.keyboard.press("a")  # A: approve it
        _panel(alice, 4, "choose")
        alice.get_by_test_id("choice-select").select_option("Grasp")
        alice.get_by_test_id("demonstrate").click()
        _panel(alice, 5, "plan")
        assert "Undo my choice" in alice.get_by_test_id("cancel").inner_text()
        alice.keyboard.press("Escape")  # Esc: undo the demonstration before it executes
        _panel(alice, 6, "choose")

        # A supervisor forgets one mapping from the knowledge tab (two clicks: arm, confirm).
        sue.get_by_test_id("tab-knowledge").click()
        sue.wait_for_selector('[data-testid="forget"]')
        rows = sue.locator('[data-testid="kb-entries"] tbody tr').count()
        sue.locator('[data-testid="forget"]').first.click()
        sue.locator('[data-testid="forget"]').first.click()
        sue.wait_for_selector('[data-testid="message"]:has-text("Forgot")')
        # A function, not an expression: polling an expression evaluates a string in the
        # page, which its Content-Security-Policy (script-src 'self') refuses.
        sue.wait_for_function(
            "(rows) => document.querySelectorAll('[data-testid=kb-entries] tbody tr').length"
            " < rows",
            arg=rows,
        )

        # The server restarts: pages notice, reconnect and re-sync by themselves.
        server.should_exit = True
        thread.join(timeout=10)
        sock.close()
        alice.wait_for_selector('[data-testid="connection"]:not([data-state="live"])')
        server, thread, sock = _serve(create_app([site], open_kb(None), users), port)
        for page in (alice, bob):
            page.wait_for_selector('[data-testid="connection"][data-state="live"]', timeout=30_000)
            _panel(page, 1, "target")  # a new server (no journal): its first decision
        for page in (alice, bob, sue):
            assert PAGE_ERRORS.get(id(page)) == [], PAGE_ERRORS.get(id(page))
    finally:
        for page in (alice, bob, sue):
            page.context.close()
        server.should_exit = True
        thread.join(timeout=10)
        sock.close()
