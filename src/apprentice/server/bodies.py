"""The request bodies (and the decision-version query parameter) of the operator app."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import Query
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


Version = Annotated[
    int | None, Query(description="the decision's version as shown (409 if it changed since)")
]


class PolicyBody(BaseModel):
    mode: Literal["ask-every-step", "auto-approval"]
    include_irreversible: bool = False
    min_count: int = Field(default=1, ge=1)
