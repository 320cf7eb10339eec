"""Bad input changes nothing: fuzzed and hand-made bad files through the CLI, in-process.

Hypothesis mutates the shipped site, teacher, IFC and knowledge-export files (see
``fuzzing.py``) and runs each through ``apprentice.cli.main`` on a copy of a KB that
already holds knowledge. Every run must end with exit 0, 1 or 2, one line on stderr,
no traceback, a JSON error object under ``--json``, and (when refused) every file in
its folder byte-identical. ``benchmarks/fuzz.py`` runs 10,000 such cases.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fuzzing
from apprentice.cli import main

EXAMPLES = fuzzing.EXAMPLES
TEACHER = fuzzing.TEACHER
SHEATHING = EXAMPLES / "sheathing.yaml"


@pytest.fixture(scope="module")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> Iterator[fuzzing.Seeds]:
    yield fuzzing.make_seeds(tmp_path_factory.mktemp("fuzz"))


def _check(result: fuzzing.Result) -> None:
    assert result.ok, (
        f"{result.outcome}: {result.reason}\n{result.case.description}\n"
        f"argv {result.case.argv_template}\nstderr {result.stderr[:2000]}\n"
        f"input {result.case.content[:600]!r}"
    )


FUZZ = settings(
    max_examples=int(os.environ.get("APPRENTICE_FUZZ_EXAMPLES", "60")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
)


@pytest.mark.parametrize("kind", fuzzing.KINDS)
@FUZZ
@given(data=st.data())
def test_fuzzed_input_is_refused_cleanly_or_runs(
    seeds: fuzzing.Seeds, kind: str, data: Any
) -> None:
    case = fuzzing.make_case(fuzzing.DataChooser(data), seeds, kind)
    _check(fuzzing.run_case(case, seeds))


# --------------------------------------------------------------------------- by hand
def _run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


@pytest.fixture()
def kb(tmp_path: Path, seeds: fuzzing.Seeds) -> Path:
    path = tmp_path / "robot.sqlite"
    assert seeds.kb is not None
    shutil.copyfile(seeds.kb, path)
    return path


def _refused(code: int, err: str, *words: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], lines[0]


def _site_text(**replace: str) -> str:
    text = SHEATHING.read_text(encoding="utf-8")
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new, 1)
    return text


def test_pose_of_1e308_is_refused_naming_component_and_field(tmp_path: Path, kb: Path) -> None:
    before = kb.read_bytes()
    site = tmp_path / "huge.yaml"
    site.write_text(_site_text(**{"[1.5, 0.0, 1.05,": "[1e308, 0.0, 1.05,"}), encoding="utf-8")
    code, out, err = _run(
        "simulate", str(site), "--teacher", str(TEACHER), "--kb", str(kb), "--json"
    )
    _refused(code, err, "huge.yaml", "component", "pose", "reach")
    error = json.loads(out)["error"]
    assert error["exit"] == 2 and error["kind"] == "input" and error["file"] == str(site)
    assert error["component"] and error["field"].startswith("pose")
    assert kb.read_bytes() == before


def test_pose_out_of_the_arms_reach_is_refused(tmp_path: Path, kb: Path) -> None:
    before = kb.read_bytes()
    site = tmp_path / "far.yaml"
    site.write_text(_site_text(**{"[1.5, 0.0, 1.05,": "[6.5, 0.0, 1.05,"}), encoding="utf-8")
    code, _, err = _run("simulate", str(site), "--teacher", str(TEACHER), "--kb", str(kb))
    _refused(code, err, "beyond its reach of 2.700 m", "handling-arm")
    assert kb.read_bytes() == before


def test_reach_comes_from_the_arm_model_when_no_reach_is_given(tmp_path: Path) -> None:
    # Without `reach`, the KR 120 R2700's catalogue reach (2.696 m) applies, not the poses.
    text = _site_text(**{"    reach: 2.7\n": "", "[1.5, 0.0, 1.05,": "[2.75, 0.0, 1.05,"})
    site = tmp_path / "catalogue.yaml"
    site.write_text(text, encoding="utf-8")
    code, _, err = _run("simulate", str(site), "--teacher", str(TEACHER))
    _refused(code, err, "2.696", "KR 120 R2700")


def test_latin1_teacher_is_refused_with_the_line(tmp_path: Path, kb: Path) -> None:
    before = kb.read_bytes()
    teacher = tmp_path / "teacher.yaml"
    text = "name: Jürgen\n" + TEACHER.read_text(encoding="utf-8")
    teacher.write_bytes(text.encode("latin-1"))
    code, _, err = _run("simulate", str(SHEATHING), "--teacher", str(teacher), "--kb", str(kb))
    _refused(code, err, "not UTF-8", "line 1, column 8")
    assert kb.read_bytes() == before


def test_teacher_missing_its_last_withdraw_is_refused_up_front(tmp_path: Path) -> None:
    teacher = tmp_path / "teacher.yaml"
    teacher.write_text(
        TEACHER.read_text(encoding="utf-8").replace(
            "nailing: [Reach(indicator), Nail, Withdraw]", "nailing: [Reach(indicator), Nail]"
        ),
        encoding="utf-8",
    )
    kb = tmp_path / "new.sqlite"
    code, _, err = _run("simulate", str(SHEATHING), "--teacher", str(teacher), "--kb", str(kb))
    _refused(code, err, "operations.nailing", "Withdraw")
    assert not kb.exists()


def test_log_into_a_missing_folder_and_kb_naming_a_folder(tmp_path: Path) -> None:
    kb = tmp_path / "new.sqlite"
    code, _, err = _run(
        "simulate", str(SHEATHING), "--teacher", str(TEACHER), "--kb", str(kb),
        "--log", str(tmp_path / "missing" / "log.jsonl"),
    )  # fmt: skip
    _refused(code, err, "folder", "does not exist")
    assert not kb.exists()
    code, _, err = _run(
        "simulate", str(SHEATHING), "--teacher", str(TEACHER), "--kb", str(tmp_path)
    )
    _refused(code, err, "names a folder")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_unwritable_kb_folder_is_refused(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        code, _, err = _run(
            "simulate", str(SHEATHING), "--teacher", str(TEACHER), "--kb", str(locked / "k.sqlite")
        )
        _refused(code, err, "not writable")
    finally:
        locked.chmod(0o700)


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (lambda e: e["entries"][0].update(last_seq="abc"), ("last_seq", "integer")),
        (lambda e: e["entries"][0].update(count=2**63), ("count", "between")),
        (lambda e: e["entries"][0].update(count="HUGE"), ("5000 digits", "line 1")),  # 5,000 digits
        (lambda e: e["entries"][0].update(primitive="Teleport"), ("unknown primitive",)),
        (lambda e: e["entries"][0].update(sda="MM=1,zz!"), ("sda", "not an SDA key")),
        (lambda e: e["entries"][0].update(sda="CC=1,MM=1"), ("order",)),
        (lambda e: e["entries"][0].update(session="Q"), ("unknown session",)),
        (lambda e: e["provenance"][0].update(session="Q"), ("provenance[0]", "session")),
        (lambda e: e.update(version=True), ("version",)),
        (lambda e: e["entries"][0].update(junk=1), ("unknown key",)),
    ],
)
def test_kb_import_refuses_bad_exports_and_changes_nothing(
    tmp_path: Path, kb: Path, seeds: fuzzing.Seeds, change: Any, words: tuple[str, ...]
) -> None:
    export = json.loads(json.dumps(seeds.export))
    change(export)
    source = tmp_path / "bad.json"
    source.write_text(json.dumps(export).replace('"HUGE"', "9" * 5000), encoding="utf-8")
    before = kb.read_bytes()
    code, _, err = _run("kb", "import", str(source), "--kb", str(kb))
    _refused(code, err, "bad.json", *words)
    assert len(err) < 500  # no echo of a 5,000-digit integer
    assert kb.read_bytes() == before


def test_deep_nesting_is_refused(tmp_path: Path, kb: Path) -> None:
    for name, text in (("deep.json", "[" * 100_000), ("deep.yaml", "a: " + "[" * 50_000)):
        source = tmp_path / name
        source.write_text(text, encoding="utf-8")
        code, _, err = _run("kb", "import", str(source), "--kb", str(kb))
        _refused(code, err, name)
        code, _, err = _run("simulate", str(source), "--teacher", str(TEACHER))
        _refused(code, err, name)


def test_a_4kb_scalar_is_not_echoed(tmp_path: Path) -> None:
    site = tmp_path / "long.yaml"
    site.write_text(_site_text(**{"name: panel-1": "name: " + "p" * 4096}), encoding="utf-8")
    code, _, err = _run("simulate", str(site), "--teacher", str(TEACHER))
    assert code == 2 and len(err) < 500, err


@pytest.mark.parametrize(
    ("cut", "words"),
    [
        (lambda raw: raw[: len(raw) // 2], ("line", "truncated")),
        (lambda raw: raw[: raw.rfind(b"END-ISO")], ("END-ISO-10303-21",)),
        (lambda raw: raw.replace(b"#6=IFCAXIS2PLACEMENT3D(#5,", b"#6=IFCAXIS2PLACEMENT3D(#6,"),
         ("#6", "itself", "line 13")),
        (lambda raw: raw.replace(b"#6=IFCAXIS2PLACEMENT3D(#5,", b"#6=IFCAXIS2PLACEMENT3D(#99999,"),
         ("#99999", "not defined")),
        (lambda raw: raw.replace(b"IFCCARTESIANPOINT", b"IFCCARTESIANPOINU", 1),
         ("IFCCARTESIANPOINU", "line 12")),
        (lambda raw: raw[:2000] + bytes([raw[2000] | 0x80]) + raw[2001:], ("byte 0x",)),
    ],
)  # fmt: skip
def test_damaged_ifc_is_exit_2_naming_the_line(
    tmp_path: Path, kb: Path, cut: Any, words: tuple[str, ...]
) -> None:
    pytest.importorskip("ifcopenshell")
    source = tmp_path / "damaged.ifc"
    source.write_bytes(cut((EXAMPLES / "sheathing.ifc").read_bytes()))
    before = kb.read_bytes()
    code, _, err = _run("simulate", str(source), "--teacher", str(TEACHER), "--kb", str(kb))
    _refused(code, err, "damaged.ifc", *words)
    assert kb.read_bytes() == before
    code, out, err = _run("bim", "validate", str(source), "--json")
    assert code == 2 and json.loads(out)["valid"] is False, err
    for word in words:
        assert word in err


def test_internal_errors_are_one_line_and_debug_shows_the_traceback(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import apprentice.cli.primitives as cli

    def broken(_args: Any) -> int:
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(cli, "cmd_primitives", broken)
    code, out, err = _run("primitives", "--json")
    assert code == 70 and "APPRENTICE_DEBUG=1" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert json.loads(out)["error"]["kind"] == "internal"
    monkeypatch.setenv("APPRENTICE_DEBUG", "1")
    code, _, err = _run("primitives")
    assert code == 70 and "Traceback" in err and "ZeroDivisionError" in err


def test_usage_errors_under_json_print_the_error_object() -> None:
    out, err = io.StringIO(), io.StringIO()
    with (
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
        pytest.raises(SystemExit) as exit_info,
    ):
        main(["kb", "show", "--json"])  # the KB argument is missing
    assert exit_info.value.code == 2
    error = json.loads(out.getvalue())["error"]
    assert error["kind"] == "usage" and error["exit"] == 2 and "kb" in error["message"]


@pytest.mark.parametrize("digits", [400, 5000])
def test_huge_integers_in_ifc_robot_attributes_are_refused(
    tmp_path: Path, kb: Path, digits: int
) -> None:
    pytest.importorskip("ifcopenshell")
    raw = (EXAMPLES / "timber.ifc").read_bytes()
    marker = b"IFCTEXT('[[1.5, 0.0, 1.026, 0.0, "
    assert marker in raw
    source = tmp_path / "huge.ifc"
    source.write_bytes(raw.replace(marker, marker + b"9" * digits + b"0", 1))
    before = kb.read_bytes()
    code, _, err = _run("simulate", str(source), "--teacher", str(TEACHER), "--kb", str(kb))
    _refused(code, err, "huge.ifc", "RBT_Table9.Pose")
    assert kb.read_bytes() == before
