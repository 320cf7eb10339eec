"""Durable jobs: the job journal, resume, exactly-once replay, atomic runs, drift repair."""

from __future__ import annotations

import json
import random
import sqlite3
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from apprentice.cli import main
from apprentice.jobs.journal import Journal
from apprentice.jobs.runner import run_journaled_job
from apprentice.knowledge.kb import KnowledgeBase, open_kb, read_knowledge
from apprentice.knowledge.sqlite import SQLiteStore
from apprentice.sequencing.teacher import load_teacher
from apprentice.site.file import load_site

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
import kill9  # noqa: E402

EXAMPLES = ROOT / "examples"
TEACHER = str(EXAMPLES / "teacher-case-studies.yaml")
SITES = [str(EXAMPLES / "sheathing.yaml"), str(EXAMPLES / "drywall.yaml")]


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def kb_state(path: Path) -> dict[str, Any]:
    return kill9.kb_state(path)


def reference(tmp: Path, capsys: pytest.CaptureFixture[str]) -> tuple[dict[str, Any], Any, Any]:
    kb, log = tmp / "ref.sqlite", tmp / "ref.jsonl"
    code, out, _ = run(
        capsys, "simulate", *SITES, "--teacher", TEACHER, "--kb", str(kb), "--log", str(log),
        "--json",
    )  # fmt: skip
    assert code == 0
    return json.loads(out), kb_state(kb), kill9.log_state(log)


# -- kill -9 ------------------------------------------------------------------------------
def test_kill_9_at_random_moments_then_resume_equals_an_uninterrupted_run(
    tmp_path: Path,
) -> None:
    """A five-site job killed at random steps (seeded) and resumed: same KB, log, report."""
    sites = kill9.five_sites(tmp_path)
    (tmp_path / "ref").mkdir()
    report, kb, log = kill9.run_job(tmp_path / "ref", sites)
    expected = (report, kill9.kb_state(kb), kill9.log_state(log))
    assert report["total"]["steps"] > 150
    rng = random.Random(8)
    kills = 0
    for trial in range(2):
        folder = tmp_path / f"trial-{trial}"
        folder.mkdir()
        # the first trial's first kill lands while the journal is made
        done, same, why = kill9.trial(folder, sites, expected, rng, kills=2, creation=trial == 0)
        assert same, why
        kills += done
    assert kills >= 3  # the harness really killed the jobs it compared


class Crash(BaseException):
    """Stands in for the power going off."""


class CrashingKB(KnowledgeBase):
    """Dies at its ``at``-th record: before writing it, or just after (before the ack)."""

    def __init__(self, path: Path, at: int, *, after_write: bool) -> None:
        super().__init__(SQLiteStore(path), location=str(path))
        self.at, self.after_write, self.calls = at, after_write, 0

    def record(self, *args: Any, **kwargs: Any) -> Any:
        self.calls += 1
        if self.calls == self.at and not self.after_write:
            raise Crash
        entry = super().record(*args, **kwargs)
        if self.calls == self.at:
            raise Crash
        return entry


@pytest.mark.parametrize("after_write", [False, True], ids=["before-kb", "after-kb"])
def test_a_stop_between_journal_kb_and_log_is_repaired_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], after_write: bool
) -> None:
    expected = reference(tmp_path, capsys)
    kb_path, log_path, j_path = tmp_path / "kb.sqlite", tmp_path / "log.jsonl", tmp_path / "j"
    journal = Journal.create(
        j_path, command="simulate", sites=SITES, kb=str(kb_path), twin=None,
        log=str(log_path), teacher=TEACHER,
    )  # fmt: skip
    kb = CrashingKB(kb_path, 17, after_write=after_write)
    from apprentice.sequencing.log import JsonlLog

    log = JsonlLog(log_path)
    with pytest.raises(Crash):
        run_journaled_job(
            [load_site(s) for s in SITES], load_teacher(TEACHER), kb, journal, observers=[log]
        )
    log.close()
    kb.close()
    last = journal.last_step()
    journal.close()
    logged = [json.loads(x)["step"] for x in log_path.read_text().splitlines()]
    assert logged[-1] == last - 1  # journaled, never acknowledged
    assert read_knowledge(kb_path).has_decision(f"{Journal.open(j_path).spec.job_id}:{last}") is (
        after_write
    )
    code, out, _ = run(capsys, "resume", str(j_path), "--json")
    assert code == 0
    assert json.loads(out) == expected[0]
    assert kb_state(kb_path) == expected[1]
    assert kill9.log_state(log_path) == expected[2]


def test_resume_of_a_torn_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    expected = reference(tmp_path, capsys)
    kb, log, journal = tmp_path / "kb.sqlite", tmp_path / "log.jsonl", tmp_path / "j.journal"
    earlier = '{"step":1,"note":"an earlier job in the same log"}\n'
    log.write_text(earlier)
    args = ["--teacher", TEACHER, "--kb", str(kb), "--log", str(log), "--journal", str(journal)]
    assert run(capsys, "simulate", *SITES, *args)[0] == 0
    text = log.read_text()
    log.write_text(text[: len(text) - 700])  # the last lines lost, the new last one torn
    code, out, _ = run(capsys, "resume", str(journal), "--json")
    assert code == 0 and json.loads(out) == expected[0]
    assert log.read_text().startswith(earlier)
    log.write_text(log.read_text()[len(earlier) :])
    assert kill9.log_state(log) == expected[2]
    assert kb_state(kb) == expected[1]


def test_simulate_refuses_a_journal_that_holds_a_job(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    journal = tmp_path / "j.journal"
    assert (
        run(capsys, "simulate", SITES[0], "--teacher", TEACHER, "--journal", str(journal))[0] == 0
    )
    before = journal.read_bytes()
    code, _, err = run(
        capsys, "simulate", SITES[0], "--teacher", TEACHER, "--journal", str(journal)
    )
    assert code == 2 and "apprentice resume" in err
    assert journal.read_bytes() == before


def test_resume_refuses_a_changed_site(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    site = tmp_path / "site.yaml"
    site.write_text(Path(SITES[0]).read_text())
    journal = tmp_path / "j.journal"
    assert (
        run(capsys, "simulate", str(site), "--teacher", TEACHER, "--journal", str(journal))[0] == 0
    )
    site.write_text(site.read_text().replace("name: Exterior wall sheathing", "name: Other"))
    code, _, err = run(capsys, "resume", str(journal))
    assert code == 2 and "changed since the job began" in err and str(site) in err


def test_resume_of_a_finished_job_prints_its_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    expected = reference(tmp_path, capsys)
    kb, journal = tmp_path / "kb.sqlite", tmp_path / "j.journal"
    code, out, _ = run(
        capsys, "simulate", *SITES, "--teacher", TEACHER, "--kb", str(kb), "--journal",
        str(journal), "--json",
    )  # fmt: skip
    assert code == 0 and json.loads(out) == expected[0]
    before = kb.read_bytes()
    code, out, _ = run(capsys, "resume", str(journal), "--json")
    assert code == 0 and json.loads(out) == expected[0]
    assert kb.read_bytes() == before


# -- exactly once ---------------------------------------------------------------------------
def test_replay_into_the_kb_that_made_the_log_counts_nothing_twice(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    kb, log = tmp_path / "kb.sqlite", tmp_path / "log.jsonl"
    args = ["--teacher", TEACHER, "--kb", str(kb), "--log", str(log)]
    assert run(capsys, "simulate", *SITES, *args)[0] == 0
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    assert all(line["decision_id"] for line in lines if line["decided_by"] != "default")
    before = kb_state(kb)
    assert run(capsys, "replay", str(log), *SITES, "--kb", str(kb))[0] == 0
    assert kb_state(kb) == before
    # Into another KB it counts once, and a second time adds nothing.
    other = tmp_path / "other.sqlite"
    assert run(capsys, "replay", str(log), *SITES, "--kb", str(other))[0] == 0
    assert kb_state(other) == before
    assert run(capsys, "replay", str(log), *SITES, "--kb", str(other))[0] == 0
    assert kb_state(other) == before


def test_replay_of_a_log_that_ends_early_writes_nothing_or_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    expected = reference(tmp_path, capsys)
    log = tmp_path / "ref.jsonl"
    partial = tmp_path / "partial.jsonl"
    partial.write_text("".join(log.read_text().splitlines(keepends=True)[:40]))
    existing = tmp_path / "existing.sqlite"
    open_kb(existing).close()
    before = existing.read_bytes()
    code, _, err = run(capsys, "replay", str(partial), *SITES, "--kb", str(existing))
    assert code == 2 and "the log ends before" in err
    assert existing.read_bytes() == before
    missing = tmp_path / "new.sqlite"
    assert run(capsys, "replay", str(partial), *SITES, "--kb", str(missing))[0] == 2
    assert not missing.exists()
    code, out, _ = run(
        capsys, "replay", str(partial), *SITES, "--kb", str(missing), "--resume", "--teacher",
        TEACHER, "--json",
    )  # fmt: skip
    assert code == 0 and json.loads(out) == expected[0]
    assert kb_state(missing) == expected[1]


# -- run-time outcomes ----------------------------------------------------------------------
def _site_with(tmp_path: Path, faults: list[dict[str, Any]], name: str = "site.yaml") -> str:
    data = yaml.safe_load(Path(SITES[0]).read_text())
    data["simulation"] = {"faults": faults}
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def test_a_teacher_that_runs_out_of_steps_rolls_the_run_back(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    short = tmp_path / "short.yaml"
    teacher = yaml.safe_load(Path(TEACHER).read_text())
    teacher["upper"] = teacher["upper"][:-1]  # no last Withdraw
    short.write_text(yaml.safe_dump(teacher))
    kb = tmp_path / "kb.sqlite"
    assert run(capsys, "simulate", SITES[0], "--teacher", TEACHER, "--kb", str(kb))[0] == 0
    before = kb.read_bytes()
    code, _, err = run(capsys, "simulate", *SITES, "--teacher", str(short), "--kb", str(kb))
    assert code == 2, err
    assert kb.read_bytes() == before
    assert not Path(str(kb) + "-wal").exists() or Path(str(kb) + "-wal").stat().st_size == 0
    fresh = tmp_path / "fresh.sqlite"
    assert run(capsys, "simulate", *SITES, "--teacher", str(short), "--kb", str(fresh))[0] == 2
    assert not fresh.exists()


def test_a_fault_at_run_time_is_exit_1_naming_primitive_and_fault(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    site = _site_with(tmp_path, [{"primitive": "Grasp", "times": 9, "kind": "slip"}])
    kb = tmp_path / "kb.sqlite"
    open_kb(kb).close()
    before = kb.read_bytes()
    code, _, err = run(capsys, "simulate", site, "--teacher", TEACHER, "--kb", str(kb))
    assert code == 1
    assert "Grasp" in err and "slip" in err and "teacher" not in err
    assert kb.read_bytes() == before


def test_a_drifted_release_is_sensed_and_repaired(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    site = _site_with(tmp_path, [{"primitive": "Release", "kind": "drift", "offset": 0.03}])
    log = tmp_path / "log.jsonl"
    code, out, err = run(
        capsys, "simulate", site, "--teacher", TEACHER, "--log", str(log), "--json"
    )
    assert code == 0, err
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    drifted = next(i for i, line in enumerate(lines) if line["outcome"] == "drift")
    after = lines[drifted + 1]
    assert after["sda_cells"].get("MT") == 1  # sensed: the sheet is off its target
    assert [line["primitive"] for line in lines[drifted + 1 : drifted + 5]] == [
        "Reach(material)",
        "Grasp",
        "Reach(target)",
        "Release",
    ]
    assert lines[-1]["primitive"] == "Finish" and lines[-1]["success"]
    assert json.loads(out)["total"]["steps"] == len(lines)


def test_a_journaled_job_on_a_memory_kb_rebuilds_its_knowledge_on_resume(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    expected = reference(tmp_path, capsys)
    journal = tmp_path / "j.journal"
    assert run(capsys, "simulate", *SITES, "--teacher", TEACHER, "--journal", str(journal))[0] == 0
    # As if stopped 20 steps into the second site: its later rows never committed.
    db = sqlite3.connect(journal)
    first = db.execute("SELECT min(step) FROM steps WHERE site = 1").fetchone()[0]
    db.execute("DELETE FROM steps WHERE step >= ?", (first + 20,))
    db.execute("UPDATE sites SET finished_steps = NULL WHERE idx = 1")
    db.commit()
    db.close()
    code, out, _ = run(capsys, "resume", str(journal), "--json")
    assert code == 0 and json.loads(out) == expected[0]


def test_a_teacher_that_ran_out_is_corrected_and_the_job_resumed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """With a journal the committed steps stay; `resume --teacher` goes on with a fixed one."""
    expected = reference(tmp_path, capsys)
    # `simulate` refuses this teacher up front (teacher_check); the run-time refusal is for
    # teachers no static check can see through, so switch the static check off here.
    import apprentice.sequencing.teacher_check as teacher_check

    monkeypatch.setattr(teacher_check, "check_teacher_covers", lambda teacher, sites: None)
    short = tmp_path / "short.yaml"
    teacher = yaml.safe_load(Path(TEACHER).read_text())
    teacher["upper"] = teacher["upper"][:-1]  # no last Withdraw
    short.write_text(yaml.safe_dump(teacher))
    kb, log, journal = tmp_path / "kb.sqlite", tmp_path / "log.jsonl", tmp_path / "j.journal"
    args = ["--teacher", str(short), "--kb", str(kb), "--log", str(log), "--journal", str(journal)]
    code, _, err = run(capsys, "simulate", *SITES, *args)
    assert code == 2 and "no step left" in err
    assert run(capsys, "resume", str(journal))[0] == 2  # the same teacher: the same refusal
    code, out, _ = run(capsys, "resume", str(journal), "--teacher", TEACHER, "--json")
    assert code == 0 and json.loads(out) == expected[0]
    assert kb_state(kb) == expected[1]
    assert kill9.log_state(log) == expected[2]


def test_a_job_runs_in_one_process_at_a_time(tmp_path: Path) -> None:
    from apprentice.jobs.journal import JournalError

    path = tmp_path / "j.journal"
    held = Journal.create(
        path, command="simulate", sites=SITES[:1], kb=None, twin=None, teacher=TEACHER
    ).lock()
    with pytest.raises(JournalError, match="running in another process"):
        Journal.open(path).lock()
    held.close()
    Journal.open(path).lock().close()
