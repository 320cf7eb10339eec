"""Site files: load, validate and write one BIM-driven job (YAML or JSON).

The file format is specified in ``interfaces.md`` (section *Site file*). Lengths
and angles are written in the file's ``units`` and converted to metres and
radians on load; :func:`site_to_mapping` converts back. Every problem is
reported as an :class:`~apprentice.errors.InputError` naming the file, the
component (or device) and the field, with the valid alternatives where there
are some. Loading never writes anything.

Public API::

    load_site(path, registry=None) -> Site
    site_from_mapping(data, *, source, registry=None) -> Site
    validate_site(site, registry=None) -> None
    site_to_mapping(site, *, units=None) -> dict
    write_site(site, path, *, units=None) -> None

This module is the package's front; the format itself lives in its modules:
:mod:`.schema` (the accepted keys and the defaults), :mod:`.values` (one value: its
type, range and units), :mod:`.parser` (the sections of a decoded mapping),
:mod:`.reader` (YAML/JSON text and files), :mod:`.checks` (cross-field validation
against the registry) and :mod:`.writer` (back to YAML/JSON, with the direct emitter
for large sites).
"""

from __future__ import annotations

from apprentice.site.file.checks import validate_site
from apprentice.site.file.reader import _Loader as _Loader  # load_teacher reads YAML with it
from apprentice.site.file.reader import load_site, site_from_mapping
from apprentice.site.file.schema import SITE_SUFFIXES
from apprentice.site.file.writer import LARGE_SITE as LARGE_SITE
from apprentice.site.file.writer import site_to_mapping, write_site

__all__ = [
    "SITE_SUFFIXES",
    "load_site",
    "site_from_mapping",
    "site_to_mapping",
    "validate_site",
    "write_site",
]
