"""The cell context a decision is taken in, so that evidence knows where it was earned.

Knowledge is stored against Scene Distance Arrays, and the same SDA means a
different thing in a different cell: ``start_connection`` with the board held At
its target is right where a second arm nails, and wrong where the arm holding the
board is the one with the nail gun. The context says, without device names, what
the handling robot does itself and which tool motions other devices do::

    handler:Grasp+Reach+Release+Withdraw|others:Cut+Drill+Nail+Screw   (case studies)
    handler:Grasp+Nail+Reach+Release+Withdraw|others:-                 (wooden frame)

A decision's context adds which of its options the scene refused
(:func:`decision_context`): the same SDA in the same cell can need different
steps when the board is held by the arm that would drill it or by another, a
fact the SDA does not show but the preconditions do. Every recorded decision
carries its context in its provenance (``Provenance.cell``); confident approval
auto-approves only what was confirmed in the same context.
"""

from __future__ import annotations

from collections.abc import Iterable

from apprentice.primitives.registry import Registry
from apprentice.site.model import Site


def cell_context(site: Site, registry: Registry, handler: str) -> str:
    """The cell context of ``site`` (see the module docstring)."""
    tool_motions = {m for method in registry.methods() for m in method.motions}
    own = sorted(
        name
        for name in dict.fromkeys(site.device(handler).primitives)
        if registry.has_primitive(name) and registry.primitive(name).is_motion
    )
    others = sorted(
        {
            name
            for device in site.cell
            if device.name != handler
            for name in device.primitives
            if name in tool_motions
        }
    )
    return f"handler:{'+'.join(own)}|others:{'+'.join(others) or '-'}"


def decision_context(cell: str, blocked: Iterable[str]) -> str:
    """``cell`` and the options the scene refused at a decision (sorted)."""
    return f"{cell}|blocked:{'+'.join(sorted(blocked)) or '-'}"
