"""The request bodies (and the decision version and plan hash) of the operator app."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import Depends, HTTPException, Query, Request
from pydantic import BaseModel, Field


class ChoiceBody(BaseModel):
    choice: str = Field(description="a primitive of the decision's options, e.g. 'Reach(material)'")
    parameters: dict[str, Any] | None = Field(
        default=None, description="parameter prompts: {'component': material name}"
    )


class TargetBody(BaseModel):
    target: str = Field(description="a remaining target workpiece to work on next")


class PlanBody(BaseModel):
    alternative: int = Field(ge=0, description="the earlier plan's alternative number")


class ForgetBody(BaseModel):
    session: str = Field(description="the session of the key, e.g. 'M'")
    sda: str = Field(description="the SDA key")
    primitive: str | None = Field(default=None, description="one mapping; none: every one")
    coworker: str | None = Field(default=None, description="only what this co-worker taught")


def required_version(
    request: Request,
    version: Annotated[
        int | None,
        Query(description='the decision\'s version as shown (or If-Match: "<version>")'),
    ] = None,
) -> int:
    """The decision version the operator saw: ``If-Match`` or ``?version=``.

    An acting route never guesses it: without one the answer is 428 (the page
    must say which version it shows), and the job answers 409 when the decision
    changed since (naming what changed).
    """
    header = request.headers.get("if-match")
    if header is not None:
        text = header.strip()
        if text.startswith("W/"):
            text = text[2:]
        text = text.strip('"')
        try:
            from_header = int(text)
        except ValueError:
            raise HTTPException(
                400, f"If-Match must be the decision version in quotes, not {header!r}"
            ) from None
        if version is not None and version != from_header:
            raise HTTPException(
                400, f"If-Match {from_header} and ?version={version} name different versions"
            )
        return from_header
    if version is None:
        raise HTTPException(
            428,
            'name the decision version you saw (If-Match: "<version>" or ?version=<version>): '
            "nothing is approved that the operator may not have seen",
        )
    return version


#: The decision version an acting route answers (required: 428 without one).
Version = Annotated[int, Depends(required_version)]
#: The content hash of the plan an approval is for (``decision.plan.hash``).
PlanHash = Annotated[
    str | None,
    Query(
        alias="plan",
        max_length=64,
        description="the shown plan's content hash (required to approve a plan: 428 without)",
    ),
]


class PolicyBody(BaseModel):
    mode: Literal["ask-every-step", "auto-approval"]
    include_irreversible: bool = False
    min_count: int = Field(default=1, ge=1)
