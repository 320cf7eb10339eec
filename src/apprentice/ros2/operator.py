"""Decisions over ROS 2, for teams whose operator tools live there (``apprentice ros2 operate``).

The session's pending decision is published as JSON on ``/apprentice/decision``
(latched ``std_msgs/String``). Answers come in two ways:

* ``std_srvs/Trigger`` services ``/apprentice/approve``, ``/apprentice/another_plan`` and
  ``/apprentice/cancel`` act on the decision pending when the call arrives (a button in
  Foxglove's service-call panel, ``ros2 service call /apprentice/approve
  std_srvs/srv/Trigger``); the answer says what was decided or why not;
* JSON commands on ``/apprentice/command`` (``std_msgs/String``) name the decision they
  answer, so a stale one is refused: ``{"verb": "approve" | "another_plan" | "cancel" |
  "demonstrate" | "reject", "decision": 12, "primitive": "Reach(material)", "by": "ana"}``;
  each result is published on ``/apprentice/command_result``.

The session is driven on the thread that calls :meth:`RosOperator.serve`; ROS 2
callbacks only hand requests over to it. ROS 2 has no users of its own: every answer is
recorded as given by the operator the command names (``by``) or, for the services, by
the name the operator node was started with. Keep the domain private (ROS_DOMAIN_ID,
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, or SROS2 on a shared network).
"""

from __future__ import annotations

import json
import queue
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from apprentice.errors import ApprenticeError
from apprentice.ros2.config import DECISION
from apprentice.ros2.node import RosNode, latched_qos
from apprentice.sequencing.events import DecisionRequested, PlanProposed, SessionFinished
from apprentice.sequencing.session import Session

COMMAND = "/apprentice/command"
COMMAND_RESULT = "/apprentice/command_result"
VERBS = ("approve", "another_plan", "cancel", "demonstrate", "reject")
#: How long a service call waits for the session thread to take it (s).
ANSWER_TIMEOUT = 10.0


@dataclass
class _Request:
    verb: str
    decision: int | None = None
    primitive: str | None = None
    by: str | None = None
    done: threading.Event = field(default_factory=threading.Event)
    result: tuple[bool, str] = (False, "not taken")


class RosOperator:
    """Publishes a session's decisions and applies the answers that come over ROS 2."""

    def __init__(self, session: Session, *, by: str = "ros2-operator") -> None:
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        self.session = session
        self.by = by
        self._requests: queue.Queue[_Request] = queue.Queue()
        self.ros = RosNode("apprentice_operator")
        node = self.ros.node
        self._decision_pub = node.create_publisher(String, DECISION, latched_qos())
        self._result_pub = node.create_publisher(String, COMMAND_RESULT, 10)
        for verb in ("approve", "another_plan", "cancel"):
            node.create_service(
                Trigger,
                f"/apprentice/{verb}",
                lambda req, resp, v=verb: self._on_service(v, resp),
            )
        node.create_subscription(String, COMMAND, self._on_command, 10)
        session.subscribe(self._on_event)
        self.results: list[dict[str, Any]] = []

    # -- the outgoing side -----------------------------------------------------------------
    def _publish_decision(self) -> None:
        from std_msgs.msg import String

        pending = self.session.pending
        data = pending.to_json() if pending is not None else {"kind": "finished"}
        self._decision_pub.publish(String(data=json.dumps(data, default=str)))

    def _on_event(self, event: object) -> None:
        if isinstance(event, DecisionRequested | PlanProposed | SessionFinished):
            self._publish_decision()

    # -- the incoming side (ROS 2 threads) -------------------------------------------------
    def _on_service(self, verb: str, resp: Any) -> Any:
        request = _Request(verb)
        self._requests.put(request)
        if not request.done.wait(ANSWER_TIMEOUT):
            resp.success, resp.message = False, "the session did not take the request in time"
            return resp
        resp.success, resp.message = request.result
        return resp

    def _on_command(self, msg: Any) -> None:
        try:
            data = json.loads(msg.data)
            verb = str(data["verb"])
            decision = data.get("decision")
            request = _Request(
                verb,
                int(decision) if decision is not None else None,
                data.get("primitive"),
                data.get("by"),
            )
        except (ValueError, KeyError, TypeError) as exc:
            self._report({"ok": False, "message": f"not a command: {exc}"})
            return
        self._requests.put(request)

    def _report(self, data: dict[str, Any]) -> None:
        from std_msgs.msg import String

        self.results.append(data)
        self._result_pub.publish(String(data=json.dumps(data)))

    # -- the session thread -----------------------------------------------------------------
    def _apply(self, request: _Request) -> tuple[bool, str]:
        session = self.session
        pending = session.pending
        if pending is None:
            return False, "no decision is pending (the job is finished)"
        if request.verb not in VERBS:
            return False, f"unknown verb {request.verb!r} (valid: {', '.join(VERBS)})"
        by = request.by or self.by
        decision = request.decision if request.decision is not None else pending.id
        verb = request.verb
        try:
            if verb in ("demonstrate", "reject"):
                if not request.primitive:
                    return False, f"{verb} needs a primitive"
                getattr(session, verb)(request.primitive, by=by, decision=decision)
            else:
                getattr(session, verb)(by=by, decision=decision)
        except ApprenticeError as exc:
            return False, str(exc)
        now = session.pending
        after = f"; now pending: {now.kind} {now.id}" if now is not None else "; job finished"
        return True, f"{verb} decision {decision} by {by}{after}"

    def serve(self, stop: threading.Event | None = None) -> None:
        """Apply incoming answers until the job is finished (or ``stop`` is set)."""
        self._publish_decision()
        while self.session.pending is not None and not (stop is not None and stop.is_set()):
            try:
                request = self._requests.get(timeout=0.1)
            except queue.Empty:
                continue
            request.result = self._apply(request)
            request.done.set()
            ok, message = request.result
            self._report({"ok": ok, "verb": request.verb, "message": message})
        self._publish_decision()

    def close(self) -> None:
        self.ros.close()


def operate(site_paths: Sequence[str], *, kb: str | None, twin: str | None, by: str) -> int:
    """``apprentice ros2 operate``: run the sites one after another, each decision
    published and answered over ROS 2; the exit status (130 after Ctrl-C)."""
    import random

    from apprentice.knowledge.kb import open_kb
    from apprentice.ros2 import require_rclpy
    from apprentice.sequencing.events import DecisionRequested, PlanProposed
    from apprentice.sequencing.session import Session
    from apprentice.site.file import load_site
    from apprentice.twin import make_twin

    require_rclpy()
    sites = [load_site(path) for path in site_paths]  # every file valid before the KB opens

    def show(event: object) -> None:
        if isinstance(event, DecisionRequested | PlanProposed):
            d = event.decision
            proposal = d.proposal.action if d.proposal is not None else "-"
            print(
                f"decision {d.id} ({d.kind}) {d.workpiece} {d.sda.key}: proposal {proposal}",
                flush=True,
            )

    with open_kb(kb) as store:
        for site in sites:
            session = Session(site, store, make_twin(twin), rng=random.Random(site.simulation.seed))
            session.subscribe(show)
            operator = RosOperator(session, by=by)
            try:
                session.setup()
                print(
                    f"{site.name}: answer on /apprentice/approve|another_plan|cancel "
                    "(std_srvs/Trigger) or /apprentice/command (JSON)",
                    flush=True,
                )
                operator.serve()
            except KeyboardInterrupt:
                return 130
            finally:
                operator.close()
                session.twin.close()
    return 0
