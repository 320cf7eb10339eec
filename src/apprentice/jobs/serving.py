"""`serve --journal`: the served job's steps are durable and come back after a restart.

The server (``apprentice.server.app.Job``) calls three hooks: ``session`` when it
starts a site (a journaled, possibly restoring session), ``answered`` after each
action (an answer that made no step yet, e.g. a chosen motion whose plan awaits
approval, so that the restarted server shows that same plan), and ``policy``
when a supervisor switches auto-approval. The decision number the pages know is
kept too, so a page open across the restart answers the same pending decision.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from apprentice.jobs.journal import (
    Journal,
    SiteJournal,
    apply_open_answers,
    kb_location,
    restore,
)
from apprentice.sequencing.approval import ApprovalPolicy, AskEveryStep
from apprentice.sequencing.session import Session

#: Verbs whose answer may make no step: what they leave open is journaled as answers.
_OPENING = (
    "approve",
    "approve_with_plan",
    "reject",
    "demonstrate",
    "another_plan",
    "use_plan",
    "cancel",
)


class ServedJournal:
    def __init__(self, journal: Journal) -> None:
        self.journal = journal

    def start(self, session_for: Callable[[SiteJournal], Session], site: int) -> Session:
        """Make a site's session on the journal, set it up and restore what it holds."""
        sink = self.journal.site_journal(site)
        session = session_for(sink)
        session.subscribe(sink.observe)
        policy = session.approval_policy
        session.approval_policy = AskEveryStep()  # the journal answers, never a policy
        try:
            session.setup()
            restore(session, sink)
            apply_open_answers(session, self.journal.open_answers(site))
        finally:
            session.approval_policy = policy
        return session

    def answered(
        self,
        site: int,
        session: Session,
        verb: str,
        steps_before: int,
        parameters: Mapping[str, Any] | None,
        by: str,
    ) -> None:
        if verb not in _OPENING or session.steps != steps_before:
            return  # it made a step: the step rows say everything
        pending = session.pending
        if verb == "another_plan" or verb == "cancel":
            self.journal.add_answer(site, {"verb": verb, "by": by})
        elif verb == "use_plan" and pending is not None and pending.plan is not None:
            self.journal.add_answer(
                site, {"verb": verb, "alternative": pending.plan.alternative, "by": by}
            )
        elif pending is not None and pending.kind == "plan" and pending.chosen is not None:
            answer: dict[str, Any] = {"verb": "choose", "choice": pending.chosen, "by": by}
            if parameters:
                answer["parameters"] = dict(parameters)
            self.journal.add_answer(site, answer)

    def save_decision(
        self,
        number: int | None,
        site: int,
        shown_before: Mapping[str, int] | None = None,
        version: int = 0,
    ) -> None:
        """Keep the decision number the pages know and, when the pending plan replaced
        another ("another plan", "use plan"), which plan was shown before it
        (``{"decision": n, "alternative": a}``): the session still holds that plan and
        offers it again after a restart, so the pages must be able to ask for it."""
        self.journal.set_meta(
            "served",
            {
                "decision": number,
                "last_step": self.journal.last_step(),
                "answers": len(self.journal.open_answers(site)),
                "shown_before": dict(shown_before) if shown_before else None,
                "version": version,
            },
        )

    def _saved_served(self, site: int) -> tuple[dict[str, Any], bool] | None:
        saved = self.journal.meta("served")
        if not isinstance(saved, dict) or saved.get("decision") is None:
            return None
        same = saved.get("last_step") == self.journal.last_step() and saved.get("answers") == len(
            self.journal.open_answers(site)
        )
        return saved, same

    def restored_decision(self, site: int) -> int | None:
        """The number to give the restored pending decision (the one before the stop if
        nothing happened since it was shown; else the next)."""
        served = self._saved_served(site)
        if served is None:
            return None
        saved, same = served
        number = int(saved["decision"])
        return number if same else number + 1

    def restored_version(self, site: int) -> int:
        """The restored decision's version as saved (0 when it is a new decision): an
        answer given at a version shown before the restart is checked against it."""
        served = self._saved_served(site)
        if served is None or not served[1]:
            return 0
        return int(served[0].get("version") or 0)

    def restored_shown_before(self, site: int) -> dict[str, int] | None:
        """The plan shown before the pending one, as saved; None when nothing was saved
        or the journal moved on after it was saved (then it may not be the one before)."""
        served = self._saved_served(site)
        if served is None or not served[1]:
            return None
        before = served[0].get("shown_before")
        if not isinstance(before, dict):
            return None
        return {"decision": int(before["decision"]), "alternative": int(before["alternative"])}

    def policy(self, mode: str, by: str, include_irreversible: bool, min_count: int) -> None:
        self.journal.set_meta(
            "policy",
            {
                "mode": mode,
                "by": by,
                "include_irreversible": include_irreversible,
                "min_count": min_count,
            },
        )

    def saved_policy(self) -> ApprovalPolicy | None:
        from apprentice.sequencing.approval import SupervisorAutoApproval

        saved = self.journal.meta("policy")
        if not isinstance(saved, dict) or saved.get("mode") in (None, "ask-every-step"):
            return None
        return SupervisorAutoApproval(
            str(saved["by"]),
            include_irreversible=bool(saved.get("include_irreversible")),
            min_count=int(saved.get("min_count", 1)),
        )


def open_served_journal(
    path: str,
    sites: list[str],
    kb: str,
    twin: str | None,
    *,
    cache: str | None = None,
    robot: str | None = None,
) -> ServedJournal:
    """The journal of `serve ... --journal PATH`: created, or reopened to restore the job."""
    from pathlib import Path

    from apprentice.errors import InputError

    p = Path(path)
    if not p.exists() or p.stat().st_size == 0:
        created = Journal.create(
            p, command="serve", sites=sites, kb=kb, twin=twin, cache=cache, robot=robot
        )
        return ServedJournal(created.lock())
    journal = Journal.open(p).lock()
    try:
        spec = journal.spec
        if spec.command != "serve":
            raise InputError(
                f"the journal of a `{spec.command}` job: continue it with `apprentice resume {p}`",
                file=str(p),
            )
        journal.check_sites(sites)
        if spec.kb != kb_location(kb):
            raise InputError(
                f"this job's knowledge base is {spec.kb}, not {kb_location(kb)}",
                file=str(p),
                field="kb",
            )
        if (spec.twin or "kinematic") != (twin or "kinematic"):
            raise InputError(
                f"this job runs on the {spec.twin or 'kinematic'} twin",
                file=str(p),
                field="twin",
            )
    except BaseException:
        journal.close()
        raise
    return ServedJournal(journal)
