"""Fuzzing apprentice's command line with mutated shipped files (tests and benchmarks/fuzz.py).

A *case* is one shipped input (site YAML/JSON, teacher, IFC, knowledge export) mutated
by one to three operations, and the command that reads it. Mutations work on the
decoded tree (delete, duplicate, retype, huge and non-finite numbers, long text,
renamed and unknown keys, name collisions, parent cycles, YAML alias cycles, deep
nesting), on IFC lines (dangling and self references, deleted, duplicated or
swapped lines, damaged numbers in the robot attributes) and on bytes (truncation,
bit flips, deleted and duplicated ranges, latin-1 and UTF-16 encodings, NUL bytes).

Every choice goes through a :class:`Chooser`: tests back it with Hypothesis'
``st.data()`` (so failures shrink), the benchmark with a seeded ``random.Random``.

:func:`run_case` runs the command in-process through ``apprentice.cli.main`` on a
copy of a knowledge base that already holds knowledge, and classifies the result:
``accepted`` (exit 0), ``refused`` (exit 2, one line, nothing changed), ``fault``
(exit 1, one line), or a failure: ``crashed`` (a traceback, exit 70 or any other
status, a multi-line or missing message, no JSON error object under ``--json``),
``hang`` (over the time limit), ``kb_changed`` (refused, yet the KB or another
file changed) and ``data_lost`` (accepted, yet the KB lost counts or provenance, a
merge of its own copy changed it, or ``bim import`` wrote a site that does not load).
:mod:`fuzzing_cli` runs cases as the real CLI in a subprocess (the slow paths) and
keeps the corpus of failing inputs.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import random
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypeVar

import yaml

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "src" / "apprentice" / "data" / "examples"
TEACHER = EXAMPLES / "teacher-case-studies.yaml"
SITES = (EXAMPLES / "sheathing.yaml", EXAMPLES / "timber.yaml")
IFCS = (EXAMPLES / "sheathing.ifc", EXAMPLES / "timber.ifc")
KINDS = ("site-yaml", "site-json", "teacher", "ifc", "kb-export", "paths")

T = TypeVar("T")


class Chooser(Protocol):
    def integer(self, low: int, high: int) -> int: ...


class RandomChooser:
    def __init__(self, rng: random.Random) -> None:
        self.rng = rng

    def integer(self, low: int, high: int) -> int:
        return self.rng.randint(low, high)


class DataChooser:
    """Choices drawn from Hypothesis' ``st.data()``, so a failing case shrinks."""

    def __init__(self, data: Any) -> None:
        from hypothesis import strategies as st

        self.data = data
        self.st = st

    def integer(self, low: int, high: int) -> int:
        value: int = self.data.draw(self.st.integers(low, high))
        return value


def pick(chooser: Chooser, items: Sequence[T]) -> T:
    return items[chooser.integer(0, len(items) - 1)]


# --------------------------------------------------------------------------- values
NASTY_NUMBERS: tuple[Any, ...] = (
    1e308,
    -1e308,
    float("nan"),
    float("inf"),
    float("-inf"),
    10**400,
    2**63,
    -(2**63) - 1,
    0,
    -1,
    5e-324,
    1e30,
    123456.789,
    2**53 + 1,
)


def _deep(depth: int) -> Any:
    value: Any = []
    for _ in range(depth):
        value = [value]
    return value


def nasty_value(chooser: Chooser) -> Any:
    options: list[Callable[[], Any]] = [
        lambda: None,
        lambda: True,
        lambda: "",
        lambda: " ",
        lambda: "x" * 4096,
        lambda: "é\u0000ü",
        lambda: "Reach(",
        lambda: "#1",
        lambda: [],
        lambda: {},
        lambda: {"zzz": 1},
        lambda: [1, 2, 3],
        lambda: _deep(5000),
        lambda: pick(chooser, NASTY_NUMBERS),
        lambda: "1e308",
        lambda: [[0.0] * 6] * 3,
    ]
    return pick(chooser, options)()


# --------------------------------------------------------------------------- trees
def _nodes(tree: Any) -> list[tuple[tuple[Any, ...], Any]]:
    """Every node with its path; each container once (trees may hold cycles), depth <= 50."""
    found: list[tuple[tuple[Any, ...], Any]] = []
    seen: set[int] = set()
    stack: list[tuple[tuple[Any, ...], Any]] = [((), tree)]
    while stack:
        path, node = stack.pop()
        found.append((path, node))
        if not isinstance(node, dict | list) or id(node) in seen or len(path) > 50:
            continue
        seen.add(id(node))
        items = node.items() if isinstance(node, dict) else enumerate(node)
        stack.extend(((*path, key), value) for key, value in reversed(list(items)))
    return found


def _get(tree: Any, path: tuple[Any, ...]) -> Any:
    for step in path:
        tree = tree[step]
    return tree


def _set(tree: Any, path: tuple[Any, ...], value: Any) -> Any:
    if not path:
        return value
    _get(tree, path[:-1])[path[-1]] = value
    return tree


def _names(tree: Any) -> list[str]:
    return [
        v["name"] for _, v in _nodes(tree) if isinstance(v, dict) and isinstance(v.get("name"), str)
    ]


def mutate_tree(chooser: Chooser, tree: Any, *, cycles: bool) -> Any:
    """One mutation of a decoded YAML/JSON tree (in place where possible)."""
    nodes = _nodes(tree)
    path, node = pick(chooser, nodes)
    operation = chooser.integer(0, 13)
    if operation >= 12:  # nudge a number a little: valid input that runs differently
        numbers = [(p, v) for p, v in nodes if isinstance(v, float) and not isinstance(v, bool)]
        if numbers:
            target, value = pick(chooser, numbers)
            return _set(tree, target, value + chooser.integer(-50, 50) / 1000)
        return tree
    if operation == 0 and path:  # delete
        parent = _get(tree, path[:-1])
        del parent[path[-1]]
        return tree
    if operation == 1:  # retype
        return _set(tree, path, nasty_value(chooser))
    if operation == 2:  # a number of a pose (or anywhere) becomes huge / non-finite
        numbers = [(p, v) for p, v in nodes if isinstance(v, int | float)]
        if numbers:
            target, _ = pick(chooser, numbers)
            return _set(tree, target, pick(chooser, NASTY_NUMBERS))
        return tree
    if operation == 3 and isinstance(node, list) and node:  # duplicate an item
        item = pick(chooser, node)
        try:
            item = copy.deepcopy(item)
        except RecursionError:  # a deep nest inserted before: share it instead
            pass
        node.insert(chooser.integer(0, len(node)), item)
        return tree
    if operation == 4 and isinstance(node, list) and len(node) > 1:  # swap
        i, j = chooser.integer(0, len(node) - 1), chooser.integer(0, len(node) - 1)
        node[i], node[j] = node[j], node[i]
        return tree
    if operation == 5 and isinstance(node, list):  # truncate
        del node[chooser.integer(0, len(node)) :]
        return tree
    if operation == 6 and isinstance(node, dict) and node:  # rename a key (a typo)
        key = pick(chooser, list(node))
        node[f"{key}x" if isinstance(key, str) else "x"] = node.pop(key)
        return tree
    if operation == 7 and isinstance(node, dict):  # unknown key
        node["zzz_unknown"] = nasty_value(chooser)
        return tree
    if operation == 8:  # text: a name collides, a parent points to itself or a sibling
        texts = [(p, v) for p, v in nodes if isinstance(v, str)]
        names = _names(tree)
        if texts:
            target, _ = pick(chooser, texts)
            replacement = pick(chooser, names) if names else "x"
            if target and target[-1] == "parent":
                owner = _get(tree, target[:-1])
                replacement = (
                    owner.get("name", replacement) if chooser.integer(0, 1) else replacement
                )
            return _set(tree, target, replacement)
        return tree
    if operation == 9 and cycles and path:  # a YAML alias cycle: a node holds its ancestor
        ancestor = _get(tree, path[: chooser.integer(0, len(path) - 1)])
        if isinstance(ancestor, dict | list):
            return _set(tree, path, ancestor)
        return tree
    if operation == 10:  # deep nesting
        return _set(tree, path, _deep(pick(chooser, (100, 1000, 20000))))
    if operation == 11 and isinstance(node, list | dict):  # empty a container
        node.clear()
        return tree
    return _set(tree, path, nasty_value(chooser))


def dump_tree(tree: Any, suffix: str) -> bytes:
    if suffix == ".json":
        try:
            return json.dumps(tree).encode()
        except (ValueError, RecursionError):
            return b"[" * 20000
    try:
        return yaml.safe_dump(tree, allow_unicode=True, sort_keys=False).encode()
    except (yaml.YAMLError, RecursionError, ValueError):
        return b"[" * 20000


# --------------------------------------------------------------------------- IFC lines
_REF = re.compile(rb"#([0-9]+)")
_NUMBER = re.compile(rb"-?[0-9]+\.[0-9]*(?:E-?[0-9]+)?|-?[0-9]+\.[0-9]+")


def mutate_ifc(chooser: Chooser, raw: bytes) -> bytes:
    lines = raw.split(b"\n")
    data = [i for i, line in enumerate(lines) if line.startswith(b"#")]
    if not data:  # cut before its data already: cut more
        return raw[: chooser.integer(0, len(raw))]
    operation = chooser.integer(0, 6)
    i = pick(chooser, data)
    line = lines[i]
    if operation == 0:  # a reference to an id that does not exist, or to itself
        refs = list(_REF.finditer(line))
        if len(refs) > 1:
            ref = pick(chooser, refs[1:])
            own = refs[0].group(1)
            new = own if chooser.integer(0, 1) else b"999999"
            lines[i] = line[: ref.start(1)] + new + line[ref.end(1) :]
    elif operation == 1:  # delete a line
        del lines[i]
    elif operation == 2:  # duplicate a line
        lines.insert(i, line)
    elif operation == 3:  # swap two lines' entities (ids stay)
        j = pick(chooser, data)
        a, b = lines[i].split(b"=", 1), lines[j].split(b"=", 1)
        lines[i], lines[j] = a[0] + b"=" + b[1], b[0] + b"=" + a[1]
    elif operation == 4:  # a number (also inside the robot attributes' JSON) goes bad
        numbers = list(_NUMBER.finditer(line))
        if numbers:
            number = pick(chooser, numbers)
            nudged = str(float(number.group(0)) + chooser.integer(-50, 50) / 1000).encode()
            bad = pick(
                chooser, (b"1E308", b"-1E308", b"1E999", b"NaN", b"9" * 400, b"1e308", nudged)
            )
            lines[i] = line[: number.start()] + bad + line[number.end() :]
    elif operation == 5:  # drop the end of the file (truncation at a line)
        lines = lines[: chooser.integer(0, len(lines) - 1)]
    else:  # break a robot attribute's JSON text
        at = line.find(b"IFCTEXT('")
        if at >= 0:
            cut = at + 9 + chooser.integer(0, max(0, len(line) - at - 12))
            lines[i] = (
                line[:cut] + pick(chooser, (b"", b"{", b"]", b'"', b"[[1e308]]")) + line[cut:]
            )
    return b"\n".join(lines)


# --------------------------------------------------------------------------- bytes
def mutate_bytes(chooser: Chooser, raw: bytes) -> bytes:
    if not raw:
        return b"\xff"
    operation = chooser.integer(0, 8)
    at = chooser.integer(0, len(raw) - 1)
    if operation == 0:  # truncate
        return raw[:at]
    if operation == 1:  # flip a bit
        return raw[:at] + bytes([raw[at] ^ (1 << chooser.integer(0, 7))]) + raw[at + 1 :]
    if operation == 2:  # delete a range
        return raw[:at] + raw[at + chooser.integer(1, 200) :]
    if operation == 3:  # duplicate a range
        end = min(len(raw), at + chooser.integer(1, 400))
        return raw[:end] + raw[at:end] + raw[end:]
    if operation == 4:  # latin-1: the same text with an accented name
        text = raw.decode("utf-8", "replace")
        return ("# Zimmermann Jürgen, Société Bâtiment\n" + text).encode("latin-1", "replace")
    if operation == 5:  # UTF-16
        return raw.decode("utf-8", "replace").encode("utf-16")
    if operation == 6:  # NUL and control bytes
        return raw[:at] + b"\x00\x01\x1b" + raw[at:]
    if operation == 7:  # random bytes
        junk = bytes(chooser.integer(0, 255) for _ in range(chooser.integer(1, 16)))
        return raw[:at] + junk + raw[at:]
    return b"\xef\xbb\xbf" + raw  # a byte-order mark


# --------------------------------------------------------------------------- cases
@dataclass
class Case:
    kind: str
    argv_template: list[str]  # {input}, {kb}, {log}, {out}, {teacher}, {site}, {dir}
    content: bytes
    suffix: str
    description: str
    #: What stands at {input} instead of ``content`` (see fuzzing_cli.SPECIAL_INPUTS):
    #: "fifo", a device path, "kb" (the KB itself), "kb-copy" (a byte copy of it).
    special: str = ""
    #: Run as the real CLI in a subprocess with a hard time limit (fuzzing_cli.run_cli).
    slow: bool = False


@dataclass
class Seeds:
    """The shipped files, decoded once, and a knowledge base that holds knowledge."""

    root: Path
    sites_yaml: list[tuple[Path, Any]] = field(default_factory=list)
    teacher: Any = None
    ifcs: list[tuple[Path, bytes]] = field(default_factory=list)
    export: Any = None
    kb: Path | None = None


def make_seeds(root: Path) -> Seeds:
    from apprentice.cli import main

    seeds = Seeds(root)
    for site in SITES:
        seeds.sites_yaml.append((site, yaml.safe_load(site.read_text(encoding="utf-8"))))
    seeds.teacher = yaml.safe_load(TEACHER.read_text(encoding="utf-8"))
    seeds.ifcs = [(p, p.read_bytes()) for p in IFCS]
    kb = root / "seed.sqlite"
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(
            ["simulate", *(str(s) for s in SITES), "--teacher", str(TEACHER), "--kb", str(kb)]
        )
        assert code == 0, "the seed job must run"
        export = root / "seed.json"
        assert main(["kb", "export", str(kb), "--out", str(export)]) == 0
    seeds.export = json.loads(export.read_text(encoding="utf-8"))
    seeds.kb = kb
    return seeds


def _mutations(chooser: Chooser) -> int:
    return chooser.integer(1, 3)


def make_case(chooser: Chooser, seeds: Seeds, kind: str | None = None) -> Case:
    kind = kind if kind is not None else pick(chooser, KINDS)
    json_flag = ["--json"] if chooser.integer(0, 1) else []
    byte_level = chooser.integer(0, 3) == 0
    if kind in ("site-yaml", "site-json"):
        path, tree = pick(chooser, seeds.sites_yaml)
        tree = copy.deepcopy(tree)
        suffix = ".yaml" if kind == "site-yaml" else ".json"
        for _ in range(_mutations(chooser)):
            tree = mutate_tree(chooser, tree, cycles=suffix == ".yaml")
        content = dump_tree(tree, suffix)
        if byte_level:
            content = mutate_bytes(chooser, content)
        command = pick(chooser, ("simulate", "simulate", "simulate", "validate"))
        if command == "validate":
            argv = ["bim", "validate", "{input}", *json_flag]
        else:
            argv = ["simulate", "{input}", "--teacher", "{teacher}", "--kb", "{kb}"]
            argv += ["--log", "{log}", *json_flag]
        return Case(kind, argv, content, suffix, f"{path.name} mutated, {command}")
    if kind == "teacher":
        tree = copy.deepcopy(seeds.teacher)
        for _ in range(_mutations(chooser)):
            tree = mutate_tree(chooser, tree, cycles=True)
        content = dump_tree(tree, ".yaml")
        if byte_level:
            content = mutate_bytes(chooser, content)
        site = str(pick(chooser, SITES))
        argv = ["simulate", site, "--teacher", "{input}", "--kb", "{kb}", "--log", "{log}"]
        return Case(kind, argv + json_flag, content, ".yaml", "teacher mutated, simulate")
    if kind == "ifc":
        path, raw = pick(chooser, seeds.ifcs)
        content = raw
        for _ in range(_mutations(chooser)):
            content = mutate_ifc(chooser, content) if not byte_level else content
        if byte_level:
            content = mutate_bytes(chooser, content)
        # bim validate runs IfcOpenShell's EXPRESS rules (seconds per file): now and then
        command = "validate" if chooser.integer(0, 39) == 0 else "simulate"
        command = "import" if command == "simulate" and chooser.integer(0, 3) == 0 else command
        if command == "simulate":
            argv = ["simulate", "{input}", "--teacher", "{teacher}", "--kb", "{kb}", *json_flag]
        elif command == "validate":
            argv = ["bim", "validate", "{input}", *json_flag]
        else:
            argv = ["bim", "import", "{input}", "--out", "{out}"]
        return Case(kind, argv, content, ".ifc", f"{path.name} mutated, {command}")
    if kind == "kb-export":
        tree = copy.deepcopy(seeds.export)
        for _ in range(_mutations(chooser)):
            tree = mutate_tree(chooser, tree, cycles=False)
        content = dump_tree(tree, ".json")
        if byte_level:
            content = mutate_bytes(chooser, content)
        command = pick(chooser, ("import", "import", "merge", "show"))
        if command == "import":
            argv = ["kb", "import", "{input}", "--kb", "{kb}"]
        elif command == "merge":
            argv = ["kb", "merge", "{kb}", "{input}"]
        else:
            argv = ["kb", "show", "{input}", *json_flag]
        return Case(kind, argv, content, ".json", f"knowledge export mutated, kb {command}")
    # paths: logs into missing folders, a KB that is a folder or not SQLite, and so on
    variant = chooser.integer(0, 5)
    site, teacher = str(SITES[0]), str(TEACHER)
    base = ["simulate", site, "--teacher", teacher]
    argvs = [
        [*base, "--kb", "{kb}", "--log", "{dir}/missing/log.jsonl"],
        [*base, "--kb", "{dir}"],
        [*base, "--kb", "{input}"],  # a KB that is not SQLite
        [*base, "--kb", "{dir}/missing/kb.sqlite"],
        [*base, "--kb", "{kb}", "--log", "{dir}"],
        ["kb", "export", "{kb}", "--out", "{dir}/missing/out.json"],
    ]
    content = pick(chooser, (b"not a database", b"SQLite format 3\x00" + b"\x00" * 100, b""))
    argv = argvs[variant] + (json_flag if argvs[variant][0] == "simulate" else [])
    return Case("paths", argv, content, ".sqlite", f"paths #{variant}")


# The running half lives in fuzzing_run.py (re-exported here for the tests and benchmark).
from fuzzing_run import Result, run_case  # noqa: E402

__all__ = ["Case", "Result", "Seeds", "make_case", "make_seeds", "run_case"]
