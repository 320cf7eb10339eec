"""Only regular files are read as inputs, and every bad input is exit 2 with one line.

Devices and FIFOs as teacher, site, log or knowledge export used to block for ever;
a KB given as a journal, a port out of range and a NUL in a name were internal errors
(exit 70) with tracebacks; ``/static/%00`` was a 500.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from apprentice.errors import InputError
from apprentice.inputs.files import check_regular_file, read_input_bytes

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "src" / "apprentice" / "data" / "examples"
TEACHER = str(EXAMPLES / "teacher-case-studies.yaml")
SITE = str(EXAMPLES / "sheathing.yaml")


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("APPRENTICE_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "apprentice.cli", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,  # a blocking read would hang here: the test fails instead
        cwd=cwd,
    )


def _one_line_exit_2(done: subprocess.CompletedProcess[str], *words: str) -> None:
    assert done.returncode == 2, (done.returncode, done.stderr[-2000:])
    assert done.stderr.count("\n") == 1, done.stderr
    assert "Traceback" not in done.stderr and "internal error" not in done.stderr
    for word in words:
        assert word in done.stderr, (word, done.stderr)


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    path = tmp_path / "pipe.yaml"
    os.mkfifo(path)
    return path


def _kb(tmp_path: Path) -> Path:
    kb = tmp_path / "kb.sqlite"
    done = _cli("simulate", SITE, "--teacher", TEACHER, "--kb", str(kb), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    return kb


# -- devices and FIFOs ----------------------------------------------------------------
@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom", "fifo"])
def test_a_device_or_fifo_as_teacher_is_refused(device: str, fifo: Path, tmp_path: Path) -> None:
    path = str(fifo) if device == "fifo" else device
    done = _cli("simulate", SITE, "--teacher", path, cwd=tmp_path)
    _one_line_exit_2(done, path, "only regular files are read")


@pytest.mark.parametrize("device", ["/dev/zero", "fifo"])
def test_kb_import_of_a_device_or_fifo_is_refused(device: str, fifo: Path, tmp_path: Path) -> None:
    path = str(fifo) if device == "fifo" else device
    done = _cli("kb", "import", path, "--kb", str(tmp_path / "kb.sqlite"), cwd=tmp_path)
    _one_line_exit_2(done, "only regular files are read")
    assert not (tmp_path / "kb.sqlite").exists()


def test_a_fifo_as_site_log_or_ifc_is_refused(fifo: Path, tmp_path: Path) -> None:
    _one_line_exit_2(_cli("simulate", str(fifo), "--teacher", TEACHER, cwd=tmp_path), "FIFO")
    ifc = tmp_path / "pipe.ifc"
    os.mkfifo(ifc)
    _one_line_exit_2(_cli("bim", "validate", str(ifc), cwd=tmp_path), "FIFO")
    log = tmp_path / "pipe.jsonl"
    os.mkfifo(log)
    _one_line_exit_2(_cli("replay", str(log), SITE, cwd=tmp_path), "FIFO")


def test_the_reader_checks_type_and_size_before_reading(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="a character device"):
        read_input_bytes("/dev/zero", "teacher")
    with pytest.raises(InputError, match="a folder"):
        check_regular_file(tmp_path, "site")
    big = tmp_path / "big.yaml"
    big.write_bytes(b"x" * 2048)
    with pytest.raises(InputError, match="2048 bytes: larger than any site file"):
        read_input_bytes(big, "site", limit=1024)
    assert read_input_bytes(big, "site") == b"x" * 2048


# -- exit 70 that were bad input ---------------------------------------------------------
def test_resume_of_a_kb_says_it_is_a_kb(tmp_path: Path) -> None:
    kb = _kb(tmp_path)
    before = kb.read_bytes()
    _one_line_exit_2(_cli("resume", str(kb), cwd=tmp_path), "a knowledge base, not a job journal")
    assert kb.read_bytes() == before


def test_journal_set_to_the_kb_is_refused(tmp_path: Path) -> None:
    kb = _kb(tmp_path)
    before = kb.read_bytes()
    done = _cli(
        "simulate", SITE, "--teacher", TEACHER, "--kb", str(kb), "--journal", str(kb), cwd=tmp_path
    )
    _one_line_exit_2(done, "--journal", "same file")
    assert kb.read_bytes() == before


@pytest.mark.parametrize("port", ["99999", "-1", "65536"])
def test_serve_with_a_port_out_of_range(port: str, tmp_path: Path) -> None:
    done = _cli("serve", SITE, "--kb", str(tmp_path / "kb.sqlite"), "--port", port, cwd=tmp_path)
    _one_line_exit_2(done, "--port", "not a TCP port")
    assert not (tmp_path / "kb.sqlite").exists()


@pytest.mark.parametrize("where", ["site name", "component name", "teacher name"])
def test_a_nul_in_a_name_is_refused(where: str, tmp_path: Path) -> None:
    site = yaml.safe_load(Path(SITE).read_text(encoding="utf-8"))
    teacher = yaml.safe_load(Path(TEACHER).read_text(encoding="utf-8"))
    if where == "site name":
        site["name"] = "wall\x00one"
    elif where == "component name":
        site["components"][0]["name"] = "panel\x00"
    else:
        teacher["name"] = "ana\x00"
    site_path, teacher_path = tmp_path / "site.yaml", tmp_path / "teacher.yaml"
    site_path.write_text(yaml.safe_dump(site), encoding="utf-8")
    teacher_path.write_text(yaml.safe_dump(teacher), encoding="utf-8")
    kb = tmp_path / "kb.sqlite"
    done = _cli(
        "simulate", str(site_path), "--teacher", str(teacher_path), "--kb", str(kb), cwd=tmp_path
    )
    _one_line_exit_2(done, "control character")
    assert not kb.exists()


def test_a_nul_in_a_site_name_never_reaches_postgresql(tmp_path: Path) -> None:
    """The same refusal with a fleet KB: the site is read before any database is asked."""
    site = yaml.safe_load(Path(SITE).read_text(encoding="utf-8"))
    site["name"] = "wall\x00one"
    path = tmp_path / "site.yaml"
    path.write_text(yaml.safe_dump(site), encoding="utf-8")
    url = "postgresql://postgres@127.0.0.1:1/none"  # nothing listens: never reached
    done = _cli("simulate", str(path), "--teacher", TEACHER, "--kb", url, "--json", cwd=tmp_path)
    assert done.returncode == 2
    error = json.loads(done.stdout)["error"]
    assert "U+0000" in error["message"] and error["field"] == "name"


# -- the web app -----------------------------------------------------------------------------
def test_static_with_a_nul_is_404(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from apprentice.knowledge.kb import open_kb
    from apprentice.server.app import create_app
    from apprentice.server.users import UserStore

    from builders import two_panel_sheathing

    app = create_app([two_panel_sheathing()], open_kb(None), UserStore(tmp_path / "u.json"))
    client = TestClient(app, raise_server_exceptions=False)
    for path in ("/static/%00", "/static/app.js%00.png", "/static/%00/x", "/static/" + "a" * 5000):
        assert client.get(path).status_code == 404, path
    assert client.get("/static/app.js").status_code in (200, 404)  # not a 500 either way
