"""Answering the pending decision: approve, confirm or reselect a target, reject,
demonstrate, cancel. Each names the decision it answers (409 when it is no longer
pending) and
the version the operator saw (If-Match or ``?version=``: 428 without, 409 when it
changed); an approval of a plan also names the plan's content hash (``?plan=``)."""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.responses import Response

from apprentice.server.access import Operator
from apprentice.server.bodies import ChoiceBody, PlanHash, TargetBody, Version
from apprentice.server.hub import Hub
from apprentice.server.job import Job
from apprentice.server.routes.common import run_action


def register_decision_routes(app: FastAPI, job: Job, hub: Hub) -> None:
    # -- acting -----------------------------------------------------------------------
    @app.post(
        "/api/decisions/{decision}/approve",
        tags=["act"],
        summary="Approve the proposal or plan, or confirm the suggested target",
    )
    async def approve(
        decision: int, user: Operator, version: Version, plan: PlanHash = None
    ) -> Response:
        return await run_action(
            hub, lambda: job.act(user, "approve", decision, version=version, plan_hash=plan)
        )

    @app.post(
        "/api/decisions/{decision}/approve-with-plan",
        tags=["act"],
        summary="Approve the proposal and the plan shown with it (one confirmation)",
    )
    async def approve_with_plan(
        decision: int, user: Operator, version: Version, plan: PlanHash = None
    ) -> Response:
        return await run_action(
            hub,
            lambda: job.act(user, "approve_with_plan", decision, version=version, plan_hash=plan),
        )

    @app.post(
        "/api/decisions/{decision}/confirm-target",
        tags=["act"],
        summary="Confirm the BIM's suggested target (approve a target decision)",
    )
    async def confirm_target(decision: int, user: Operator, version: Version) -> Response:
        return await run_action(hub, lambda: job.act(user, "approve", decision, version=version))

    @app.post("/api/decisions/{decision}/reselect-target", tags=["act"])
    async def reselect_target(
        decision: int, body: TargetBody, user: Operator, version: Version
    ) -> Response:
        return await run_action(
            hub,
            lambda: job.act(user, "reselect_target", decision, target=body.target, version=version),
        )

    @app.post(
        "/api/decisions/{decision}/reject",
        tags=["act"],
        summary="Reject the proposal and choose another primitive",
    )
    async def reject(decision: int, body: ChoiceBody, user: Operator, version: Version) -> Response:
        return await run_action(
            hub,
            lambda: job.act(
                user,
                "reject",
                decision,
                choice=body.choice,
                parameters=body.parameters,
                version=version,
            ),
        )

    @app.post(
        "/api/decisions/{decision}/demonstrate",
        tags=["act"],
        summary="Choose a primitive (a demonstration, or the proposal itself)",
    )
    async def demonstrate(
        decision: int, body: ChoiceBody, user: Operator, version: Version
    ) -> Response:
        return await run_action(
            hub,
            lambda: job.act(
                user,
                "demonstrate",
                decision,
                choice=body.choice,
                parameters=body.parameters,
                version=version,
            ),
        )

    @app.post(
        "/api/decisions/{decision}/cancel",
        tags=["act"],
        summary="Cancel the chosen primitive before it executes",
    )
    async def cancel(decision: int, user: Operator, version: Version) -> Response:
        return await run_action(hub, lambda: job.act(user, "cancel", decision, version=version))
