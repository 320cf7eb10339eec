"""Reading a site file: YAML/JSON text (or another format, by suffix) -> a checked Site.

:func:`load_site` reads the file, :func:`_decode` turns its text into plain data (duplicate
keys and syntax errors are InputErrors naming the line), and :func:`site_from_mapping`
parses it (:mod:`~apprentice.site.file.parser`) and validates it
(:mod:`~apprentice.site.file.checks`). :class:`_Loader` is also the teacher file's YAML.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from apprentice.errors import InputError
from apprentice.inputs.text import decode_utf8, yaml_problem
from apprentice.primitives import Registry
from apprentice.site.file.checks import validate_site
from apprentice.site.file.parser import _Parser
from apprentice.site.file.schema import SITE_SUFFIXES
from apprentice.site.model import Site
from apprentice.site.readers import reader_for

if TYPE_CHECKING:
    _BaseLoader = yaml.SafeLoader
else:
    _BaseLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _Loader(_BaseLoader):
    """Safe YAML that rejects duplicate keys and reads ``1e-3`` as a number."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[object] = set()
        for key_node, _value in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=deep)
            try:
                duplicate = key in seen
            except TypeError:  # unhashable key: the base class reports it
                continue
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    "while reading a mapping",
                    node.start_mark,
                    f"duplicate key {key!r}",
                    key_node.start_mark,
                )
            seen.add(key)
        return super().construct_mapping(node, deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _decode(text: str, suffix: str, source: str) -> object:
    if suffix == ".json":

        def pairs(items: list[tuple[str, Any]]) -> dict[str, Any]:
            result: dict[str, Any] = {}
            for key, value in items:
                if key in result:
                    raise InputError(f"not valid JSON: duplicate key {key!r}", file=source)
                result[key] = value
            return result

        try:
            return json.loads(text, object_pairs_hook=pairs)
        except json.JSONDecodeError as exc:
            raise InputError(
                f"not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})", file=source
            ) from None
        except (RecursionError, ValueError) as exc:  # deep nesting, 5,000-digit integers
            raise InputError(f"not valid JSON: {yaml_problem(exc, text)}", file=source) from None
    try:
        return yaml.load(text, Loader=_Loader)  # _Loader is a SafeLoader
    except (RecursionError, ValueError) as exc:
        raise InputError(f"not valid YAML: {yaml_problem(exc, text)}", file=source) from None
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc)
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        raise InputError(f"not valid YAML: {problem}{where}", file=source) from None


def site_from_mapping(data: object, *, source: str, registry: Registry | None = None) -> Site:
    """Parse and validate a decoded site file; ``source`` names the file in messages."""
    site = _Parser(source).site(data)
    validate_site(site, registry)
    return site


def load_site(path: str | Path, registry: Registry | None = None) -> Site:
    """Read a site from ``.yaml``/``.yml``/``.json`` (or ``.ifc``, via the IFC importer)."""
    path = Path(path)
    source = str(path)
    suffix = path.suffix.lower()
    if path.exists():
        from apprentice.inputs.files import check_regular_file

        check_regular_file(path, "site")  # /dev/zero, a FIFO: refused before reading
    if suffix not in (".yaml", ".yml", ".json"):
        reader = reader_for(suffix, source)
        if reader is not None:
            site = reader(path, registry)
            if not isinstance(site, Site):
                raise TypeError(f"{suffix} reader returned {type(site).__name__}, not a Site")
            return site
    if suffix not in SITE_SUFFIXES:
        raise InputError(
            f"unknown site file suffix {path.suffix!r}", file=source, valid=SITE_SUFFIXES
        )
    from apprentice.inputs.files import read_input_bytes

    raw = read_input_bytes(path, "site")
    text = decode_utf8(raw, source)
    return site_from_mapping(_decode(text, suffix, source), source=source, registry=registry)
