"""The served job's JSON views: what a screen shows of the job.

:class:`JobViews` is the read side of :class:`~apprentice.server.job.Job` (which
inherits it): the scene, the pending decision, plans and their previews, the
state broadcast, progress, the site geometry, the step log, metrics, the
knowledge browser and the cell model. It reads the job's state and changes only
what the pages were shown (decision versions, cached previews, the cell view).
"""

from __future__ import annotations

import collections
import hashlib
import json
import threading
from typing import Any

from apprentice.knowledge.kb import KnowledgeBase
from apprentice.primitives.base import Action
from apprentice.scene.pose import Pose
from apprentice.sequencing.approval import ApprovalPolicy, AskEveryStep
from apprentice.sequencing.metrics import Counts, metrics_of
from apprentice.sequencing.session import PendingDecision, Session
from apprentice.server.cell_view import CellView
from apprentice.server.job_types import ActionError
from apprentice.server.plain import fits, progress, say
from apprentice.server.recording import Recording
from apprentice.site.model import Component, Site
from apprentice.twin.base import Plan, Twin
from apprentice.twin.world import WorldState

#: Log lines and per-workpiece rows sent with every state broadcast (clients fetch the rest).
LOG_TAIL = 40
WORKPIECE_TAIL = 3


def content_hash(plan: Plan) -> str:
    """What an approval of ``plan`` names: a hash of its content (device, component,
    path, timing and joint motion), so an approval is for exactly the motion shown."""
    content = {
        **plan.summary(),
        "device": plan.request.device,
        "component": plan.request.component,
        "instance": plan.request.instance,
        "tool_path": [p.as_list() for p in plan.tool_path],
        "times": list(plan.times),
        "joint_names": list(plan.joint_names),
        "joint_trajectory": [list(q) for q in plan.joint_trajectory],
    }
    text = json.dumps(content, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _pose(p: Pose) -> list[float]:
    return [round(v, 6) for v in p.as_tuple()]


class JobViews:
    """The JSON views of the served job; :class:`~apprentice.server.job.Job` holds the state."""

    # -- the job's state these views read (set by Job.__init__) ---------------------
    sites: list[Site]
    kb: KnowledgeBase
    lock: threading.RLock
    site_index: int
    session: Session | None
    twin: Twin | None
    policy: ApprovalPolicy
    policy_by: str | None
    log: collections.deque[dict[str, Any]]
    log_total: int
    per_workpiece: dict[tuple[int, str], Counts]
    workpiece_order: list[tuple[int, str]]
    per_site: list[Counts]
    per_session: dict[str, Counts]
    finished: set[tuple[int, str]]
    material_of: dict[tuple[int, str], str]
    used_materials: set[tuple[int, str]]
    touched: set[str]
    kb_records: int
    decision_id: int | None
    actions: collections.deque[dict[str, Any]]
    decision_version: int
    recording: Recording
    _decision_print: str | None
    version_note: str
    preview_plan: Plan | None
    previous_plans: dict[int, dict[str, Any]]
    halt: dict[str, Any] | None
    news: collections.deque[dict[str, Any]]
    workpiece_steps: dict[tuple[int, str], int]
    cell_view: CellView | None
    _cell_index: int
    _plan_previews: dict[int, dict[str, Any] | None]

    # -- the site being worked on -------------------------------------------------
    @property
    def site(self) -> Site:
        return self.sites[self.site_index]

    @property
    def done(self) -> bool:
        return self.session is None or (
            self.session.done and self.site_index + 1 >= len(self.sites)
        )

    # -- materials --------------------------------------------------------------
    def available_materials(self, workpiece: str) -> list[str]:
        """Materials of the workpiece's type not yet used by a finished workpiece."""
        site = self.site
        kind = site.component(workpiece).type or ""
        return [
            m.name
            for m in site.materials
            if (m.type or "") == kind and (self.site_index, m.name) not in self.used_materials
        ]

    def _material_prompt(self, pending: PendingDecision) -> dict[str, Any] | None:
        if pending.kind != "choose" or pending.layer != "upper":
            return None
        if not any(o.endswith("(material)") for o in pending.options):
            return None
        available = self.available_materials(pending.workpiece)
        current = self.material_of.get((self.site_index, pending.workpiece))
        default = current if current in available else (available[0] if available else None)
        return {
            "type": self.site.component(pending.workpiece).type,
            "available": available,
            "default": default,
            "for": [o for o in pending.options if o.endswith("(material)")],
        }

    # -- the cell model ---------------------------------------------------------------
    def cell_json(self) -> dict[str, Any]:
        with self.lock:
            view = self._cell()
            data = dict(view.to_json())
            data["site_index"] = self.site_index
            data["joint_values"] = self._joints(view)
            return data

    def _cell(self) -> CellView:
        if self.cell_view is None or self._cell_index != self.site_index:
            try:
                self.cell_view = CellView(self.site)
            except ImportError as error:
                raise ActionError(
                    503,
                    f"the cell model needs MuJoCo ({error.name or error}): "
                    "pip install 'apprentice[sim]'",
                ) from None
            self._cell_index = self.site_index
            self._plan_previews.clear()
            devices = self.cell_view.to_json()["devices"]
            self.recording.limits = {
                name: {"joints": d["joints"], "lower": d["lower"], "upper": d["upper"]}
                for name, d in devices.items()
            }
        return self.cell_view

    def _joints(self, view: CellView) -> dict[str, list[float]]:
        world = self._world()
        tcp = dict(world.tcp) if world is not None else {}
        return view.joints(self.twin, tcp)

    def _world(self) -> WorldState | None:
        world = getattr(self.twin, "world", None)
        return world if isinstance(world, WorldState) else None

    def scene(self) -> dict[str, Any]:
        session, site = self.session, self.site
        assert session is not None
        world = self._world()
        view = None if world is not None else (self.twin.sense() if self.twin else None)
        devices = []
        for device in site.cell:
            if world is not None:
                tcp, held = world.tcp[device.name], world.holding.get(device.name)
            elif view is not None:
                tcp, held = view.tcp(device.name), view.held_by(device.name)
            else:
                tcp, held = device.home_pose, None
            devices.append(
                {
                    "name": device.name,
                    "kind": device.kind,
                    "base": _pose(device.base),
                    "tcp": _pose(tcp),
                    "holding": held,
                }
            )

        def pose_of(name: str) -> Pose:
            if world is not None:
                return world.pose_of(name)
            if view is not None:
                return view.pose(name)
            return site.component(name).pose

        moved: dict[str, list[float]] = {}
        for name in sorted(self.touched):
            if name in site.by_name:
                pose = pose_of(name)
                if pose != site.component(name).pose:
                    moved[name] = _pose(pose)
        current = session.workpiece
        suggested = None
        pending = session.pending
        if pending is not None and pending.kind == "target":
            suggested = pending.workpiece
        completed: dict[str, list[str]] = {}
        focus = current.name if current is not None else suggested
        if focus is not None:
            for instance in site.instances_of(focus):
                if world is not None:
                    done = world.completed.get(instance.name, set())
                elif view is not None:
                    done = set(view.completed(instance.name))
                else:
                    done = set()
                completed[instance.name] = sorted(done)
                pose = pose_of(instance.name)
                if pose != instance.pose:
                    moved[instance.name] = _pose(pose)
        index = self.site_index
        targets = {}
        for target in site.targets:
            if (index, target.name) in self.finished:
                status = "built"
            elif current is not None and target.name == current.name:
                status = "current"
            else:
                status = "pending"
            targets[target.name] = status
        return {
            "devices": devices,
            "moved": moved,
            "targets": targets,
            "current": current.name if current is not None else None,
            "suggested": suggested,
            "layer": session.layer if current is not None else None,
            "completed": completed,
            "materials": {wp: m for (i, wp), m in self.material_of.items() if i == index},
            "used": sorted(m for i, m in self.used_materials if i == index),
        }

    def pending_json(self) -> dict[str, Any] | None:
        session = self.session
        pending = session.pending if session is not None else None
        if pending is None:
            return None
        data = pending.to_json()
        data["engine_id"] = data["id"]
        data["id"] = self.decision_id
        if pending.kind == "plan":
            verbs = ["approve", "another_plan", "cancel"]
        elif pending.kind == "target":
            verbs = ["approve", "reselect_target"]
        elif pending.proposal is None:
            verbs = ["demonstrate"]
        else:
            verbs = ["approve", "reject", "demonstrate"]
        site = self.site
        data["material"] = self._material_prompt(pending)
        data["needs_person"] = self.policy.needs_person(pending)
        data["say"] = self._say_decision(pending)
        if pending.kind == "choose":
            world = self._world()
            material = self.material_of.get((self.site_index, pending.workpiece))
            device = None
            if pending.layer == "bottom" and self.log:
                device = self._bottom_device(pending)
            data["choices"] = fits(
                pending.options,
                world=world,
                site=site,
                layer=pending.layer,
                workpiece=pending.workpiece,
                material=material,
                handler=session.handler if session is not None else "",
                instance=pending.instance,
                device=device,
                available=self.available_materials(pending.workpiece),
            )
            if pending.proposal is not None:
                primitive = Action.parse(pending.proposal.action).primitive
                registry = session.registry if session is not None else None
                irreversible = bool(registry and registry.primitive(primitive).irreversible)
                data["proposal"]["irreversible"] = irreversible
                if self.preview_plan is not None:
                    data["proposal"]["plan"] = self._plan_dict(self.preview_plan)
                    verbs.insert(0, "approve_with_plan")
                    verbs.append("another_plan")  # every proposal that moves an arm
        if pending.kind == "plan" and pending.plan is not None:
            data["plan"]["hash"] = content_hash(pending.plan)
        if pending.kind == "plan":
            data["previous_plans"] = list(self.previous_plans.values())
            if self.previous_plans:
                verbs.append("use_plan")
        data["verbs"] = verbs
        # The version counts changes of what the operator is shown (the 3D previews,
        # added once a page asked for the cell model, are not a change of the decision).
        printed = json.dumps(data, sort_keys=True, default=str)
        if self._decision_print is not None and printed != self._decision_print:
            self.decision_version += 1
            self.version_note = self._version_change(self._decision_print, data)
        self._decision_print = printed
        data["version"] = self.decision_version
        if self.cell_view is not None:
            if pending.kind == "plan" and pending.plan is not None:
                data["plan"]["preview"] = self._plan_preview(pending.plan)
            proposal = data.get("proposal")
            if proposal and proposal.get("plan") and self.preview_plan is not None:
                proposal["plan"]["preview"] = self._plan_preview(self.preview_plan)
        return data

    def _version_change(self, before: str, now: dict[str, Any]) -> str:
        old = json.loads(before)
        changed = [k for k in now if old.get(k) != now.get(k)]
        if "needs_person" in changed:
            return f"the approval policy changed to {self.policy.name}"
        if "material" in changed:
            return "the materials available changed"
        return "changed: " + ", ".join(changed)

    def _bottom_device(self, pending: PendingDecision) -> str | None:
        for line in reversed(self.log):
            if line.get("workpiece") != pending.workpiece:
                break
            device = (line.get("parameters") or {}).get("device")
            if isinstance(device, str):
                return device
        return None

    def _plan_dict(self, plan: Plan) -> dict[str, Any]:
        data: dict[str, Any] = {
            **plan.summary(),
            "component": plan.request.component,
            "instance": plan.request.instance,
            "tool_path": [p.as_list() for p in plan.tool_path],
            "times": list(plan.times),
            "joint_names": list(plan.joint_names),
            "joint_trajectory": [list(q) for q in plan.joint_trajectory],
        }
        data["hash"] = content_hash(plan)
        return data

    def _plan_json(self, pending: PendingDecision) -> dict[str, Any]:
        assert pending.plan is not None
        data = self._plan_dict(pending.plan)
        data["decision"] = self.decision_id
        if self.cell_view is not None:
            data["preview"] = self._plan_preview(pending.plan)
        return data

    def _plan_preview(self, plan: Plan) -> dict[str, Any] | None:
        key = id(plan)
        if key not in self._plan_previews:
            view = self._cell()
            start = self._joints(view).get(plan.request.device)
            self._plan_previews[key] = view.preview(plan, start)
            while len(self._plan_previews) > 16:
                self._plan_previews.pop(next(iter(self._plan_previews)))
        return self._plan_previews[key]

    def _say_decision(self, pending: PendingDecision) -> dict[str, Any]:
        site = self.site
        if pending.kind == "target":
            return {"next": f"start {pending.workpiece} (the BIM's next target)", "who": "BIM"}
        if pending.kind == "plan":
            assert pending.chosen is not None
            who = {
                "learned": "robot's proposal",
                "demonstrated": "your choice",
            }.get(pending.decided_by or "", "")
            return {
                "next": say(pending.chosen, site, pending.workpiece, pending.instance),
                "who": who,
            }
        if pending.proposal is None:
            return {"next": "show the robot what comes next", "who": "not learned yet"}
        counts = pending.proposal.evidence.counts
        taught = counts.get(pending.proposal.action, 0)
        times = "once" if taught == 1 else f"{taught} times"
        return {
            "next": say(pending.proposal.action, site, pending.workpiece, pending.instance),
            "who": f"robot's proposal, taught {times}",
        }

    def metrics(self, tail: int | None = None) -> dict[str, Any]:
        order = self.workpiece_order if tail is None else self.workpiece_order[-tail:]
        start = len(self.workpiece_order) - len(order)
        rows = []
        for offset, key in enumerate(order):
            counts = self.per_workpiece[key]
            rows.append(
                {
                    "index": start + offset,
                    "site": key[0],
                    "name": key[1],
                    **counts.to_json(),
                    "failed": counts.failed,
                    "metrics": metrics_of(counts),
                }
            )
        total = Counts()
        for counts in self.per_site:
            total = total.plus(counts)
        return {
            "total": {**total.to_json(), "failed": total.failed},
            "metrics": metrics_of(total),
            "sites": [
                {"index": i, "name": s.name, **c.to_json(), "metrics": metrics_of(c)}
                for i, (s, c) in enumerate(zip(self.sites, self.per_site, strict=True))
            ],
            "sessions": [
                {"session": k, **c.to_json(), "metrics": metrics_of(c)}
                for k, c in sorted(self.per_session.items())
            ],
            "workpieces": rows,
            "workpiece_count": len(self.workpiece_order),
        }

    def state(self) -> dict[str, Any]:
        session = self.session
        assert session is not None
        return {
            "job": {
                "site_index": self.site_index,
                "site": self.site.name,
                "sites": [s.name for s in self.sites],
                "done": self.done,
                "steps": session.steps,
                "remaining_targets": session.remaining_targets(),
            },
            "decision": self.pending_json(),
            "scene": self.scene(),
            "metrics": self.metrics(WORKPIECE_TAIL),
            "log": list(self.log)[-LOG_TAIL:],
            "log_total": self.log_total,
            "actions": list(self.actions)[-20:],
            "policy": {
                "name": self.policy.name,
                "mode": "ask-every-step"
                if isinstance(self.policy, AskEveryStep)
                else "auto-approval",
                "by": self.policy_by,
            },
            "knowledge": {
                "keys": self.kb.size(),
                "recorded": self.kb_records,
                "location": self.kb.location,
            },
            "halt": self.halt,
            "news": list(self.news)[-8:],
            "progress": self._progress(),
            "joints": self._joints(self.cell_view) if self.cell_view is not None else None,
        }

    def _progress(self) -> dict[str, Any]:
        session = self.session
        assert session is not None
        current = session.workpiece
        pending = session.pending
        name = current.name if current is not None else (pending.workpiece if pending else None)
        index = self.site_index
        done_steps = self.workpiece_steps.get((index, name), 0) if name else 0
        previous = None
        for key in reversed(self.workpiece_order):
            if key[0] == index and key in self.finished:
                previous = self.workpiece_steps.get(key)
                break
        instances: dict[str, int] = {}
        if name is not None and name in self.site.by_name:
            for c in self.site.instances_of(name):
                method = c.method or ""
                instances[method] = instances.get(method, 0) + 1
        return progress(self.site, name, done_steps, previous, instances)

    # -- read models --------------------------------------------------------------
    def site_json(self, index: int | None = None) -> dict[str, Any]:
        with self.lock:
            i = self.site_index if index is None else index
            if not 0 <= i < len(self.sites):
                raise ActionError(404, f"no site {i}", [str(k) for k in range(len(self.sites))])
            site = self.sites[i]

            def component(c: Component) -> dict[str, Any]:
                return {
                    "name": c.name,
                    "family": c.family,
                    "layer": c.layer,
                    "type": c.type,
                    "order": c.order,
                    "parent": c.parent,
                    "method": c.method,
                    "pose": _pose(c.pose),
                    "poses": [_pose(p) for p in c.poses],
                    "attributes": dict(c.attributes),
                }

            return {
                "index": i,
                "name": site.name,
                "source": site.source,
                "components": [component(c) for c in site.components],
                "devices": [
                    {
                        "name": d.name,
                        "kind": d.kind,
                        "primitives": list(d.primitives),
                        "base": _pose(d.base),
                        "home": _pose(d.home_pose),
                        "reach": d.reach,
                    }
                    for d in site.cell
                ],
                "targets": [c.name for c in site.targets],
            }

    def log_json(self, after: int, limit: int) -> dict[str, Any]:
        with self.lock:
            lines = [line for line in self.log if line["step"] > after][:limit]
            first = self.log[0]["step"] if self.log else None
            return {"lines": lines, "total": self.log_total, "first_kept": first}

    def metrics_json(self) -> dict[str, Any]:
        with self.lock:
            return self.metrics()

    def knowledge_json(
        self, session: str | None, query: str | None, limit: int, offset: int
    ) -> dict[str, Any]:
        with self.lock:
            rows = list(self.kb.store.rows())
            lines = list(self.kb.store.provenance())
        taught: dict[tuple[str, str, str], dict[str, int]] = {}
        kinds: dict[tuple[str, str, str], collections.Counter[str]] = {}
        people: dict[str, collections.Counter[str]] = {}
        for p in lines:
            key = (p.session, p.sda, p.action)
            by = taught.setdefault(key, {})
            by[p.coworker] = by.get(p.coworker, 0) + 1
            kinds.setdefault(key, collections.Counter())[p.decided_by] += 1
            people.setdefault(p.coworker, collections.Counter())[p.decided_by] += 1
        sessions: dict[str, dict[str, Any]] = {}
        for r in rows:
            info = sessions.setdefault(
                r.session, {"session": r.session, "sdas": set(), "entries": 0, "count": 0}
            )
            info["sdas"].add(r.sda)
            info["entries"] += 1
            info["count"] += r.count
        selected = [
            r
            for r in rows
            if (session is None or r.session == session)
            and (not query or query.lower() in f"{r.sda} {r.action}".lower())
        ]
        selected.sort(key=lambda r: (-r.last_seq, r.session, r.sda))
        page = selected[offset : offset + limit]
        return {
            "keys": self.kb.size(),
            "location": self.kb.location,
            "sessions": [
                {**{k: v for k, v in s.items() if k != "sdas"}, "sdas": len(s["sdas"])}
                for s in sorted(sessions.values(), key=lambda s: str(s["session"]))
            ],
            "coworkers": [
                {
                    "name": name,
                    "demonstrated": c["demonstrated"],
                    "learned": c["learned"],
                    "total": sum(c.values()),
                }
                for name, c in sorted(people.items())
            ],
            "entries": [
                {
                    "session": r.session,
                    "sda": r.sda,
                    "methods": r.methods,
                    "primitive": r.action,
                    "count": r.count,
                    "last_seq": r.last_seq,
                    "taught_by": taught.get((r.session, r.sda, r.action), {}),
                    "demonstrated": kinds.get((r.session, r.sda, r.action), collections.Counter())[
                        "demonstrated"
                    ],
                    "learned": kinds.get((r.session, r.sda, r.action), collections.Counter())[
                        "learned"
                    ],
                }
                for r in page
            ],
            "matched": len(selected),
            "offset": offset,
        }
