"""Merges count a decision once (by its id), and no command overwrites its own input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest

from apprentice.cli import main
from apprentice.knowledge.kb import open_kb, read_knowledge

EXAMPLES = Path(__file__).resolve().parents[1] / "src" / "apprentice" / "data" / "examples"
TEACHER = str(EXAMPLES / "teacher-case-studies.yaml")


def _taught(folder: Path, name: str, *sites: str) -> Path:
    kb = folder / name
    paths = [str(EXAMPLES / f"{site}.yaml") for site in sites]
    assert main(["simulate", *paths, "--teacher", TEACHER, "--kb", str(kb)]) == 0
    return kb


def _state(path: Path) -> dict[str, Any]:
    kb = read_knowledge(path)
    try:
        return kb.to_json()
    finally:
        kb.close()


def _counts(path: Path) -> dict[tuple[str, str, str], int]:
    return {(e["session"], e["sda"], e["primitive"]): e["count"] for e in _state(path)["entries"]}


@pytest.fixture
def kb(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> Path:
    path = _taught(tmp_path, "k.sqlite", "sheathing")
    capsys.readouterr()
    return path


def test_merging_a_kb_into_itself_is_refused_and_changes_nothing(
    kb: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = kb.read_bytes()
    assert main(["kb", "merge", str(kb), str(kb)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "never merged into itself" in err
    assert kb.read_bytes() == before
    # the same file under another name (a symbolic link) too
    link = kb.with_name("link.sqlite")
    link.symlink_to(kb)
    assert main(["kb", "merge", str(kb), str(link)]) == 2
    assert kb.read_bytes() == before


def test_merging_a_byte_copy_is_a_no_op(
    kb: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    copy = tmp_path / "copy.sqlite"
    shutil.copyfile(kb, copy)
    counts = _counts(kb)
    lines = len(_state(kb)["provenance"])
    assert main(["kb", "merge", str(kb), str(copy)]) == 0
    assert "merged 0 mappings" in capsys.readouterr().out
    assert _counts(kb) == counts  # not doubled (71 -> 142 before)
    assert len(_state(kb)["provenance"]) == lines


def test_importing_a_kb_into_itself_is_refused(
    kb: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = kb.read_bytes()
    assert main(["kb", "import", str(kb), "--kb", str(kb)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "imported into itself" in err
    assert kb.read_bytes() == before


def test_importing_its_own_export_twice_counts_once(
    kb: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    export = tmp_path / "k.json"
    assert main(["kb", "export", str(kb), "--out", str(export)]) == 0
    counts = _counts(kb)
    for _ in range(2):
        assert main(["kb", "import", str(export), "--kb", str(kb)]) == 0
    assert _counts(kb) == counts
    fresh = tmp_path / "fresh.sqlite"
    for _ in range(2):
        assert main(["kb", "import", str(export), "--kb", str(fresh)]) == 0
    assert _counts(fresh) == counts  # the first import adds, the second adds nothing
    capsys.readouterr()


def test_merge_sums_different_decisions_and_skips_the_shared_ones(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = _taught(tmp_path, "a.sqlite", "sheathing")
    b = _taught(tmp_path, "b.sqlite", "sheathing")  # another run: other decision ids
    both = tmp_path / "both.sqlite"
    assert main(["kb", "merge", str(both), str(a), str(b), str(a), str(b)]) == 0
    summed = _counts(both)
    ca, cb = _counts(a), _counts(b)
    assert summed == {key: ca.get(key, 0) + cb.get(key, 0) for key in ca.keys() | cb.keys()}
    assert len(_state(both)["provenance"]) == len(_state(a)["provenance"]) * 2
    # merging the merged KB back into a adds exactly b's decisions
    assert main(["kb", "merge", str(a), str(both)]) == 0
    assert _counts(a) == summed
    capsys.readouterr()


def test_memory_merge_is_idempotent_too(kb: Path) -> None:
    target = open_kb(None)
    source = read_knowledge(kb)
    first = target.merge_from(source)
    again = target.merge_from(source)
    assert first > 0 and again == 0
    assert sum(r.count for r in target.store.rows()) == sum(r.count for r in source.store.rows())
    source.close()


def test_export_never_overwrites_its_kb(kb: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = kb.read_bytes()
    assert main(["kb", "export", str(kb), "--out", str(kb)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and "same file" in err
    assert kb.read_bytes() == before  # still the SQLite KB, not its JSON


@pytest.mark.parametrize(
    "flags",
    [
        ("--journal", "{kb}"),
        ("--log", "{kb}"),
        ("--log", "{teacher}"),
        ("--journal", "{site}"),
        ("--cache", "{kb}"),
    ],
)
def test_simulate_never_writes_over_an_input(
    flags: tuple[str, str], kb: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    teacher = tmp_path / "teacher.yaml"
    shutil.copyfile(TEACHER, teacher)
    site = tmp_path / "site.yaml"
    shutil.copyfile(EXAMPLES / "sheathing.yaml", site)
    flag, target = flags
    target = target.format(kb=kb, teacher=teacher, site=site)
    before = {p: p.read_bytes() for p in (kb, teacher, site)}
    args = ["simulate", str(site), "--teacher", str(teacher), "--kb", str(kb), flag, target]
    assert main([*args, "--json"]) == 2
    error = json.loads(capsys.readouterr().out)["error"]
    assert "same file" in error["message"] and error["exit"] == 2
    assert {p: p.read_bytes() for p in before} == before
