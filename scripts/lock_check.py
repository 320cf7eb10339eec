"""Is requirements/lock.txt current for pyproject.toml? (`bash scripts/lock.sh --check`)

Offline and fast: no index is asked. The lock is current when every requirement of the
locked groups (the runtime dependencies and the extras named in the lock's header
command) is met by exactly one pin ``name==version`` of the lock, every pin carries at
least one ``--hash``, and no pin is listed twice. A new release on PyPI never makes the
lock stale; a new or tightened requirement in pyproject.toml does, until someone runs
``bash scripts/lock.sh``. Prints one line; exit status 0 (current) or 1 (stale).

    python scripts/lock_check.py [LOCK] [PYPROJECT]
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

try:
    from packaging.markers import default_environment
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name
    from packaging.version import Version
except ImportError:  # a fresh venv before the lock is installed: pip's own copy
    from pip._vendor.packaging.markers import default_environment  # type: ignore[no-redef]
    from pip._vendor.packaging.requirements import Requirement  # type: ignore[no-redef]
    from pip._vendor.packaging.utils import canonicalize_name  # type: ignore[no-redef]
    from pip._vendor.packaging.version import Version  # type: ignore[no-redef]

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements" / "lock.txt"
PYPROJECT = ROOT / "pyproject.toml"
#: The extras the lock covers (scripts/lock.sh compiles these).
EXTRAS = ("test", "ros")
#: The interpreter and platform the lock is for (scripts/lock.sh: --python-version 3.11, linux).
ENVIRONMENT = {
    **default_environment(),
    "python_version": "3.11",
    "python_full_version": "3.11.0",
    "sys_platform": "linux",
    "platform_system": "Linux",
    "platform_machine": "x86_64",
    "os_name": "posix",
    "implementation_name": "cpython",
    "platform_python_implementation": "CPython",
}
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?==([^\s;\\]+)")


def read_pins(lock_text: str) -> tuple[dict[str, Version], list[str]]:
    """The lock's pins (canonical name → version) and the problems seen reading it."""
    pins: dict[str, Version] = {}
    problems: list[str] = []
    current: str | None = None
    hashed: dict[str, bool] = {}
    for raw in lock_text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if raw[:1].isspace() or line.startswith("--hash"):
            if current is not None and "--hash=" in line:
                hashed[current] = True
            continue
        match = _PIN.match(line)
        if match is None:
            problems.append(f"line is not a pin name==version: {line[:60]!r}")
            current = None
            continue
        name = canonicalize_name(match.group(1))
        if name in pins:
            problems.append(f"{name} is pinned twice")
        pins[name] = Version(match.group(3))
        hashed[name] = "--hash=" in line
        current = name
    problems += [f"{name} has no --hash" for name, ok in sorted(hashed.items()) if not ok]
    return pins, problems


def requirements(pyproject_text: str, extras: tuple[str, ...] = EXTRAS) -> list[Requirement]:
    """The runtime requirements and those of the locked extras."""
    project = tomllib.loads(pyproject_text)["project"]
    found = [Requirement(text) for text in project.get("dependencies", [])]
    optional = project.get("optional-dependencies", {})
    for extra in extras:
        if extra not in optional:
            raise KeyError(f"pyproject.toml has no extra {extra!r}")
        found += [Requirement(text) for text in optional[extra]]
    return found


def stale_reasons(lock_text: str, pyproject_text: str) -> list[str]:
    """Why the lock does not cover pyproject.toml (empty: it does)."""
    pins, problems = read_pins(lock_text)
    own = canonicalize_name(tomllib.loads(pyproject_text)["project"]["name"])
    for req in requirements(pyproject_text):
        if req.marker is not None and not req.marker.evaluate(ENVIRONMENT):
            continue
        name = canonicalize_name(req.name)
        if name == own:
            continue
        if name not in pins:
            problems.append(f"{req} is required by pyproject.toml but not pinned")
        elif not req.specifier.contains(pins[name], prereleases=True):
            problems.append(f"{req} is required but the lock pins {name}=={pins[name]}")
    return problems


def main(argv: list[str]) -> int:
    lock = Path(argv[0]) if argv else LOCK
    pyproject = Path(argv[1]) if len(argv) > 1 else PYPROJECT
    if not lock.is_file():
        print(f"lock: {lock} does not exist: run `bash scripts/lock.sh`", file=sys.stderr)
        return 1
    problems = stale_reasons(
        lock.read_text(encoding="utf-8"), pyproject.read_text(encoding="utf-8")
    )
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        print(
            f"lock: {lock.name} is stale for {pyproject.name}: {problems[0]}{more}; "
            "run `bash scripts/lock.sh`",
            file=sys.stderr,
        )
        return 1
    print(f"lock: {lock.name} is current for {pyproject.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
