"""The lock file of reproducible installs (scripts/lock.sh, scripts/lock_check.py)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements" / "lock.txt"
PYPROJECT = ROOT / "pyproject.toml"


def _lock_check() -> ModuleType:
    spec = importlib.util.spec_from_file_location("lock_check", ROOT / "scripts" / "lock_check.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def lock_check() -> ModuleType:
    return _lock_check()


def test_the_lock_is_current_for_pyproject() -> None:
    # After a dependency changes in pyproject.toml this fails until `bash scripts/lock.sh`.
    done = subprocess.run(
        ["bash", str(ROOT / "scripts" / "lock.sh"), "--check"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert "is current" in done.stdout


def test_every_pin_is_exact_and_hashed(lock_check: ModuleType) -> None:
    pins, problems = lock_check.read_pins(LOCK.read_text(encoding="utf-8"))
    assert problems == []
    # the runtime, test and ros groups are all in it
    for name in ("numpy", "pyyaml", "pytest", "mypy", "ifcopenshell", "ros-jazzy-rclpy"):
        assert name in pins, name
    assert "apprentice" not in pins  # the project itself is installed with --no-deps -e .


def test_a_new_requirement_makes_the_lock_stale(lock_check: ModuleType) -> None:
    lock = LOCK.read_text(encoding="utf-8")
    pyproject = PYPROJECT.read_text(encoding="utf-8")
    grown = pyproject.replace('    "pyyaml>=6",\n', '    "pyyaml>=6",\n    "no-such-package>=1",\n')
    assert grown != pyproject
    reasons = lock_check.stale_reasons(lock, grown)
    assert len(reasons) == 1 and "no-such-package>=1" in reasons[0]
    assert "not pinned" in reasons[0]


def test_a_tightened_bound_makes_the_lock_stale(lock_check: ModuleType) -> None:
    lock = LOCK.read_text(encoding="utf-8")
    pyproject = PYPROJECT.read_text(encoding="utf-8")
    pins, _ = lock_check.read_pins(lock)
    above = f"{pins['numpy'].major + 100}"
    tight = pyproject.replace('"numpy>=1.26"', f'"numpy>={above}"')
    reasons = lock_check.stale_reasons(lock, tight)
    assert len(reasons) == 1 and f"lock pins numpy=={pins['numpy']}" in reasons[0]


def test_a_requirement_for_another_platform_is_not_needed(lock_check: ModuleType) -> None:
    lock = LOCK.read_text(encoding="utf-8")
    pyproject = PYPROJECT.read_text(encoding="utf-8")
    other = pyproject.replace(
        '    "pyyaml>=6",\n', '    "pyyaml>=6",\n    "pywin32>=300; sys_platform == \'win32\'",\n'
    )
    assert lock_check.stale_reasons(lock, other) == []


def test_unhashed_or_doubled_pins_are_refused(lock_check: ModuleType) -> None:
    text = "numpy==2.0.0\nnumpy==2.0.1 \\\n    --hash=sha256:00\n"
    _, problems = lock_check.read_pins(text)
    assert "numpy is pinned twice" in problems
    _, problems = lock_check.read_pins("pyyaml==6.0\n")
    assert problems == ["pyyaml has no --hash"]
    _, problems = lock_check.read_pins("pyyaml>=6 \\\n    --hash=sha256:00\n")
    assert problems and "not a pin" in problems[0]


def test_check_command_names_the_cure(tmp_path: Path) -> None:
    stale = tmp_path / "lock.txt"
    stale.write_text("pyyaml==6.0.2 \\\n    --hash=sha256:00\n", encoding="utf-8")
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "lock_check.py"), str(stale), str(PYPROJECT)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "stale" in lines[0] and "bash scripts/lock.sh" in lines[0]


def test_test_script_installs_from_the_lock() -> None:
    script = (ROOT / "scripts" / "test.sh").read_text(encoding="utf-8")
    assert "bash scripts/lock.sh --check" in script
    assert "pip install -q --require-hashes -r requirements/lock.txt" in script
    assert "pip install -q --no-deps -e ." in script
    assert 'APPRENTICE_DEPS:-lock}" = newest' in script
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "bash scripts/lock.sh" in readme
