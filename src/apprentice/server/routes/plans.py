"""A plan decision's other plans: ask for another one, or go back to one shown before."""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.responses import Response

from apprentice.server.access import Operator
from apprentice.server.bodies import PlanBody, Version
from apprentice.server.hub import Hub
from apprentice.server.job import Job
from apprentice.server.routes.common import run_action


def register_plan_routes(app: FastAPI, job: Job, hub: Hub) -> None:
    @app.post("/api/decisions/{decision}/another-plan", tags=["act"])
    async def another_plan(decision: int, user: Operator, version: Version) -> Response:
        return await run_action(
            hub, lambda: job.act(user, "another_plan", decision, version=version)
        )

    @app.post(
        "/api/decisions/{decision}/use-plan",
        tags=["act"],
        summary="Go back to a plan shown before for this choice (it is offered again)",
    )
    async def use_plan(decision: int, body: PlanBody, user: Operator, version: Version) -> Response:
        return await run_action(
            hub,
            lambda: job.act(
                user, "use_plan", decision, version=version, alternative=body.alternative
            ),
        )
