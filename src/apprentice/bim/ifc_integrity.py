"""Integrity of an IFC file's STEP text (ISO 10303-21), checked before IfcOpenShell parses it.

IfcOpenShell reads a truncated or damaged file without complaint: a file cut off in
the middle loads as a valid job with its last fasteners silently missing. This fast
pass over the text finds what a cut, a flipped byte or a bad edit leaves behind:

* the frame: ``ISO-10303-21;``, a ``HEADER`` with ``FILE_DESCRIPTION``,
  ``FILE_NAME`` and ``FILE_SCHEMA``, ``DATA`` sections closed by ``ENDSEC;`` and
  the file closed by ``END-ISO-10303-21;`` (a truncated file has none);
* every instance: ``#id=ENTITY(...);`` with balanced parentheses and closed strings,
  an id used once, no reference to itself and none to an id that is not defined;
* bytes: STEP text is 7-bit; a control character, or a byte above 0x7f outside a
  string (or not UTF-8 inside one), is a damaged byte;
* with IfcOpenShell's schema at hand (:func:`check_ifc_schema_names`): entity names
  the schema knows and the number of attributes each entity has.

Problems are :class:`~apprentice.errors.InputError` naming the file, the instance
and the line (field ``line N``). The pass is linear in the file size (regular
expressions over the text, one dictionary of ids).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from apprentice.errors import InputError

__all__ = ["IfcText", "check_ifc_file", "check_ifc_schema_names", "check_ifc_text"]


_INSTANCE = re.compile(r"#([0-9]+)\s*=\s*(.*)\Z", re.S)
_SIMPLE = re.compile(r"([A-Za-z][A-Za-z0-9_]*)\s*\((.*)\)\s*\Z", re.S)
_COMPLEX = re.compile(r"\((.*)\)\s*\Z", re.S)
_REFERENCE = re.compile(r"#([0-9]+)")
_PART = re.compile(r"([A-Za-z][A-Za-z0-9_]*)\s*\(")
_BAD_BYTES = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")
_HEADER_ENTITIES = ("FILE_DESCRIPTION", "FILE_NAME", "FILE_SCHEMA")


@dataclass
class IfcText:
    """What the pass found: instance id -> (entity name, offset, argument count).

    ``count`` is -1 for a complex instance ``#id=(A(...)B(...))``; ``text`` is the
    STEP text with strings and comments blanked (newlines kept, so offsets map to
    the file's lines).
    """

    schema: str | None = None
    instances: dict[int, tuple[str, int, int]] = field(default_factory=dict)
    text: str = ""

    def offset_of(self, number: int) -> int:
        """Where instance ``#number`` is defined (found on demand: errors only)."""
        known = self.instances.get(number, ("", -1, 0))[1]
        if known >= 0:
            return known
        found = re.search(rf"(?:^|;)\s*#{number}\s*=", self.text)
        if found is None:
            return 0
        return found.start() + (1 if self.text[found.start()] == ";" else 0)

    def line_of(self, offset: int) -> int:
        """The line of the statement that starts at ``offset`` (after its whitespace)."""
        text = self.text
        while offset < len(text) and text[offset].isspace():
            offset += 1
        return text.count("\n", 0, offset) + 1


_STRING_ONE_LINE = re.compile(r"'(?:[^'\n]|'')*'")
_STRING_OR_COMMENT = re.compile(r"'(?:[^']|'')*'|/\*.*?\*/", re.S)
_GROUP = re.compile(r"\([^()]*\)")
_NESTED_GROUP = re.compile(r"\([^();]*\)(?=\s*[,)])")
_REDUCED_INSTANCE = re.compile(r"#([0-9]+)\s*=\s*([A-Za-z][A-Za-z0-9_]*)\s*\(([^()]*)\)\s*\Z")
_ALL_INSTANCES = re.compile(
    r"(?:^|(?<=;))\s*#([0-9]+)\s*=\s*([A-Za-z][A-Za-z0-9_]*)\s*\(([^();]*)\)\s*(?=;)"
)
_DEFINITION_OR_REFERENCE = re.compile(r"#([0-9]+)\s*(=)?")
_NON_NEWLINE = re.compile(r"[^\n]")


def _top_level_arguments(body: str) -> int | None:
    """Number of top-level arguments of ``body`` (strings blanked), None if unbalanced."""
    previous = None
    while previous != body:  # drop innermost groups until none is left (C-speed passes)
        previous = body
        body = _GROUP.sub("0", body)
    if "(" in body or ")" in body:
        return None
    return 0 if not body.strip() else body.count(",") + 1


def _blank(match: re.Match[str]) -> str:
    token = match.group(0)
    if token.startswith("'"):  # a string stays one (empty) argument, newlines kept
        return "''" + "\n" * token.count("\n")
    return _NON_NEWLINE.sub(" ", token)  # a comment is whitespace


def check_ifc_text(raw: bytes, source: str) -> IfcText:
    """Check the STEP text ``raw``; raise :class:`InputError` at the first problem."""
    text = raw.decode("latin-1")

    def fail(message: str, where: str, offset: int, instance: int | None = None) -> InputError:
        # Line numbers are only counted for the error (blanking keeps every newline).
        while offset < len(where) and where[offset] in " \t\r\n":
            offset += 1
        return InputError(
            message,
            file=source,
            component=None if instance is None else f"#{instance}",
            field=f"line {where.count(chr(10), 0, offset) + 1}",
        )

    bad = _BAD_BYTES.search(text)
    if bad is not None:
        raise fail(f"control byte 0x{ord(bad.group(0)):02x} in the STEP text", text, bad.start())
    ascii_only = text.isascii()
    if not ascii_only:  # bytes above 0x7f: only inside strings, and as UTF-8
        for match in _STRING_OR_COMMENT.finditer(text):
            inner = match.group(0)
            if inner.startswith("'") and not inner.isascii():
                try:
                    inner.encode("latin-1").decode("utf-8")
                except UnicodeDecodeError as exc:
                    raise fail(
                        f"byte 0x{ord(inner[exc.start]):02x} in a string is not UTF-8 "
                        "(a damaged byte?)",
                        text,
                        match.start() + exc.start,
                    ) from None

    # Strings and comments may hold ; # ( ) =: blank them (keeping every newline).
    blank = _STRING_ONE_LINE.sub("''", text)
    if "/*" in blank or "'" in blank.replace("''", ""):
        blank = _STRING_OR_COMMENT.sub(_blank, blank)
    unquoted = blank.replace("''", "  ")
    stray = min((i for i in (unquoted.find("'"), unquoted.find("/*")) if i >= 0), default=-1)
    if stray >= 0:
        raise fail("a string or comment is never closed (truncated file?)", blank, stray)
    high = None if ascii_only else re.search(r"[^\x00-\x7f]", blank)
    if high is not None:
        raise fail(
            f"byte 0x{ord(high.group(0)):02x} outside a string: STEP text is 7-bit "
            "(a damaged byte?)",
            blank,
            high.start(),
        )

    # Nested groups become "0" in C-level passes (a group followed by ',' or ')' is an
    # argument; the entity's own group is followed by ';'), so each simple instance
    # reads #id=NAME(a,b,...) and its top-level arguments can be counted.
    reduced = blank
    while True:
        shorter = _NESTED_GROUP.sub("0", reduced)
        if shorter == reduced:
            break
        reduced = shorter
    pieces = blank.split(";")
    statements = reduced.split(";")
    if len(statements) != len(pieces):  # cannot happen: groups hold no ';' once blanked
        statements = pieces
    starts = [0]
    for piece in pieces[:-1]:
        starts.append(starts[-1] + len(piece) + 1)
    result = IfcText(text=blank)

    def at(index: int, message: str, instance: int | None = None) -> InputError:
        return fail(message, blank, starts[index], instance)

    def walk(fast: bool) -> int:
        """The statements in order: the frame always, instances one by one unless fast."""
        instances = result.instances
        section: str | None = None
        seen_start = seen_end = False
        header_seen: set[str] = set()
        hashes = 0
        last_index = len(statements) - 1
        for index, statement in enumerate(statements):
            body = statement.strip()
            if not body:
                continue
            if index == last_index:  # the text after the last ';'
                raise at(index, f"the file ends inside a statement ({body[:30]!r}...): truncated?")
            if section == "DATA" and body[0] == "#":
                hashes += 1
                if fast:
                    continue
                simple = _REDUCED_INSTANCE.match(body)
                if simple is not None:
                    number = int(simple.group(1))
                    name = simple.group(2).upper()
                    arguments = simple.group(3)
                    count = arguments.count(",") + 1 if arguments.strip() else 0
                else:
                    original = pieces[index].strip()
                    instance = _INSTANCE.match(original)
                    if instance is None:
                        raise at(index, f"not an instance '#id=ENTITY(...)': {original[:40]!r}")
                    number = int(instance.group(1))
                    value = instance.group(2)
                    if _COMPLEX.match(value) is None:
                        raise at(index, f"#{number} is not ENTITY(...): {value[:40]!r}", number)
                    if _top_level_arguments(value) is None:
                        raise at(index, f"unbalanced parentheses in #{number}", number)
                    name = "+".join(p.upper() for p in _PART.findall(value)) or "?"
                    count = -1
                if number in instances:
                    first = result.line_of(instances[number][1])
                    raise at(index, f"#{number} is defined twice (first on line {first})", number)
                instances[number] = (name, starts[index], count)
                continue
            word = body.upper()
            if seen_end:
                raise at(index, "text after END-ISO-10303-21;")
            if not seen_start:
                if word != "ISO-10303-21":
                    raise at(index, "not a STEP file: it must start with ISO-10303-21;")
                seen_start = True
                continue
            if word == "END-ISO-10303-21":
                if section is not None:
                    raise at(index, f"END-ISO-10303-21 inside the {section} section (no ENDSEC)")
                seen_end = True
                continue
            if word in ("HEADER", "DATA") or word.startswith("DATA("):
                if section is not None:
                    raise at(index, f"{word} inside the {section} section (no ENDSEC)")
                if word == "HEADER" and header_seen:
                    raise at(index, "a second HEADER section")
                section = "HEADER" if word == "HEADER" else "DATA"
                continue
            if word == "ENDSEC":
                if section is None:
                    raise at(index, "ENDSEC without a section")
                if section == "HEADER":
                    missing = [h for h in _HEADER_ENTITIES if h not in header_seen]
                    if missing:
                        raise at(index, f"the header has no {', '.join(missing)}")
                section = None
                continue
            if section == "HEADER":
                entity = _SIMPLE.match(pieces[index].strip())
                if entity is None:
                    raise at(index, f"not a header entity: {body[:40]!r}")
                header_seen.add(entity.group(1).upper())
                continue
            if section == "DATA":
                raise at(index, f"not an instance '#id=ENTITY(...)': {body[:40]!r}")
            raise at(index, f"{body[:40]!r} outside any section")
        if not seen_start:
            raise fail("empty file: not a STEP file", blank, 0)
        if section is not None:
            raise fail(
                f"the file ends inside the {section} section: no ENDSEC and no "
                "END-ISO-10303-21 (truncated?)",
                blank,
                len(blank),
            )
        if not seen_end:
            raise fail("the file ends without END-ISO-10303-21; (truncated?)", blank, len(blank))
        return hashes

    hashes = walk(fast=True)
    bulk = _ALL_INSTANCES.findall(reduced)
    if len(bulk) == hashes:
        result.instances = {
            int(n): (name.upper(), -1, arguments.count(",") + 1 if arguments.strip() else 0)
            for n, name, arguments in bulk
        }
    if len(bulk) != hashes or len(result.instances) != hashes:
        result.instances = {}
        walk(fast=False)  # complex instances, or a problem to name: one by one
    found = re.search(r"FILE_SCHEMA\s*\(\s*\(\s*'([^']*)'", text, re.I)
    result.schema = found.group(1) if found else None

    # References: one pass over every #id token (a definition has '=' after it).
    defined = result.instances
    referenced: set[str] = set()
    current = ""
    for number, equals in _DEFINITION_OR_REFERENCE.findall(blank):
        if equals:
            current = number
        elif number == current:
            value = int(number)
            raise fail(
                f"#{value} ({defined.get(value, ('?',))[0]}) refers to itself",
                blank,
                result.offset_of(value),
                value,
            )
        else:
            referenced.add(number)
    dangling = {int(r) for r in referenced - {str(n) for n in defined}} - defined.keys()
    if dangling:  # name the first instance that refers to one (error path only)
        current_id: int | None = None
        for number, equals in _DEFINITION_OR_REFERENCE.findall(blank):
            if equals:
                current_id = int(number)
            elif int(number) in dangling and current_id is not None:
                name = defined.get(current_id, ("?",))[0]
                raise fail(
                    f"#{current_id} ({name}) refers to #{number}, which is not defined "
                    "(dangling reference)",
                    blank,
                    result.offset_of(current_id),
                    current_id,
                )
    return result


def check_ifc_schema_names(found: IfcText, source: str) -> None:
    """Entity names and attribute counts against IfcOpenShell's schema (if it knows it)."""
    if found.schema is None:
        return
    try:
        import ifcopenshell.ifcopenshell_wrapper as wrapper

        schema: Any = wrapper.schema_by_name(found.schema.split()[0])
    except Exception:  # unknown schema or no IfcOpenShell: nothing to check
        return
    known: dict[str, int | None] = {}
    for number, (name, _offset, count) in found.instances.items():
        if count < 0:
            continue
        if name not in known:
            try:
                declaration = schema.declaration_by_name(name)
                known[name] = len(declaration.all_attributes())
            except Exception:  # IfcOpenShell raises plain exceptions
                known[name] = None
        expected = known[name]
        if expected == count:
            continue
        line = found.line_of(found.offset_of(number))
        if expected is None:
            raise InputError(
                f"{name} is not an entity of {found.schema} (a damaged name?)",
                file=source,
                component=f"#{number}",
                field=f"line {line}",
            )
        raise InputError(
            f"{name} has {count} attributes, {found.schema} defines {expected}",
            file=source,
            component=f"#{number}",
            field=f"line {line}",
        )


def check_ifc_file(path: str | Path) -> IfcText:
    """Read ``path`` and run both checks; InputError naming the line at the first problem."""
    from apprentice.inputs.files import read_input_bytes

    p = Path(path)
    raw = read_input_bytes(p, "IFC")
    found = check_ifc_text(raw, str(p))
    check_ifc_schema_names(found, str(p))
    return found


def explain_ifc_failure(path: str | Path, error: BaseException) -> InputError | None:
    """Why reading ``path`` failed with ``error``, if the file breaks its schema.

    The text pass cannot see an attribute that refers to an entity of the wrong
    type (a property set where units belong); the importer then fails deep inside.
    On such a failure, IfcOpenShell's schema validation (without EXPRESS rules,
    fast) is asked for the first instance that breaks the schema; it becomes the
    error, naming the instance and its line. None when the file is valid (then the
    failure is a bug, not bad input).
    """
    try:
        import ifcopenshell.validate
    except ImportError:
        return None
    validate: Any = ifcopenshell.validate
    source = str(path)
    logger: Any = validate.json_logger()
    try:
        validate.validate(source, logger, express_rules=False)
    except Exception:  # IfcOpenShell could not even read it: report the original error
        return InputError(f"cannot read IFC ({type(error).__name__}: {error})", file=source)
    for statement in logger.statements:
        if statement.get("level", "error") != "error":
            continue
        instance = statement.get("instance")
        number = getattr(instance, "id", lambda: None)() if instance is not None else None
        text = " ".join(str(statement.get("message", "")).split())
        line = None
        if number:
            try:
                found = check_ifc_text(Path(source).read_bytes(), source)
                if number in found.instances:
                    line = found.line_of(found.offset_of(number))
            except (OSError, InputError):
                line = None
        entity = getattr(instance, "is_a", lambda: "an instance")()
        return InputError(
            f"{entity} does not follow the schema: {text}",
            file=source,
            component=f"#{number}" if number else None,
            field=f"line {line}" if line else None,
        )
    return None
