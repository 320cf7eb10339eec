"""The ``apprentice`` command line: one module per command group.

======================  ==========================================================
``cli.job``             ``simulate``, ``resume``, ``replay``
``cli.reproduce``       ``reproduce``
``cli.kb``              ``kb show | export | import | merge | migrate | sync | conflicts``
``cli.primitives``      ``primitives``
``cli.bim``             ``bim import | export | frame | validate``
``cli.snapshot``        ``snapshot``
``cli.serve``           ``serve``, ``users add | list | remove``
``cli.ros2``            ``ros2 cell | operate``
``cli.explain``         ``explain``
======================  ==========================================================

Each parses its flags in one place, builds one options object (a job's
:class:`~apprentice.jobs.options.JobOptions`) and calls the library; the library
never imports this package. Heavy dependencies (IfcOpenShell, MuJoCo, rclpy,
FastAPI) are imported when a command runs, not when the parser is built.

Exit status: 0 success, 1 a run that did not reproduce / a fault it could not
recover from, 2 bad input (the message on stderr names file, component, field),
70 an internal error (:mod:`apprentice.errors.rendering`). Every input is read and
validated before a knowledge base is opened, so a bad file never changes an
existing KB.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from apprentice import __version__
from apprentice.cli import bim, explain, job, kb, primitives, reproduce, ros2, serve, snapshot
from apprentice.errors.rendering import JsonErrorParser, run_command

__all__ = ["build_parser", "main"]

#: The command groups, in the order ``apprentice --help`` lists them.
GROUPS = (job, reproduce, kb, primitives, bim, snapshot, serve, ros2, explain)


def build_parser() -> argparse.ArgumentParser:
    parser = JsonErrorParser(
        prog="apprentice",
        description="Construction robots that learn motion sequences from their co-workers.",
    )
    parser.add_argument("--version", action="version", version=f"apprentice {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in GROUPS:
        group.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # Every failure is one line (and a JSON error object with --json): see errors.rendering.
    raw = list(sys.argv[1:] if argv is None else argv)
    JsonErrorParser.json_mode = "--json" in raw
    parser = build_parser()
    args = parser.parse_args(raw)
    return run_command(lambda: int(args.func(args)), json_mode=bool(getattr(args, "json", False)))
