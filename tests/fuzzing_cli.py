"""The fuzz suite's real-CLI half: slow paths, hostile inputs, and the failure corpus.

* :func:`run_cli` runs a case as ``python -m apprentice.cli`` in a subprocess (its own
  process group) with a hard time limit: a read that blocks, a server that starts, a
  physics run that does not end are killed and counted as ``hang``, never waited for.
* :func:`slow_case` makes cases for the paths the in-process fuzzing visits rarely:
  ``bim validate`` (IfcOpenShell's EXPRESS rules) on a mutated IFC, and ``simulate
  --twin mujoco`` on a mutated site.
* :func:`special_case` hands the CLI what a hostile user would: a FIFO, ``/dev/zero``
  or ``/dev/urandom`` as an input, the KB itself (or a byte copy) as both input and
  output, a KB as a journal, a port out of range, an empty journal.
* :func:`save_case` / :func:`load_corpus` keep every input that ever failed under
  ``tests/fuzz_corpus/`` (one folder per case: ``case.json`` and its input), replayed
  by ``tests/test_fuzz_corpus.py``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import fuzzing
from fuzzing import Case, Chooser, Seeds, pick
from fuzzing_run import (
    Result,
    _snapshot,
    changed_files,
    classify,
    data_lost,
    kb_summary,
    materialize,
)

CORPUS = Path(__file__).resolve().parent / "fuzz_corpus"
CLI_KINDS = ("special", "ifc-validate", "site-mujoco")

#: (description, argv template, special input, suffix): what a hostile user tries.
SPECIAL_INPUTS: tuple[tuple[str, list[str], str, str], ...] = (
    ("FIFO as teacher", ["simulate", "{site}", "--teacher", "{input}"], "fifo", ".yaml"),
    ("/dev/zero as teacher", ["simulate", "{site}", "--teacher", "{input}"], "/dev/zero", ""),
    ("/dev/urandom as teacher", ["simulate", "{site}", "--teacher", "{input}"], "/dev/urandom", ""),
    ("FIFO as site", ["simulate", "{input}", "--teacher", "{teacher}"], "fifo", ".yaml"),
    ("FIFO as IFC", ["bim", "validate", "{input}"], "fifo", ".ifc"),
    ("kb import of /dev/zero", ["kb", "import", "{input}", "--kb", "{kb}"], "/dev/zero", ""),
    ("kb import of a FIFO", ["kb", "import", "{input}", "--kb", "{kb}"], "fifo", ".json"),
    ("FIFO as log to replay", ["replay", "{input}", "{site}", "--kb", "{kb}"], "fifo", ".jsonl"),
    ("kb merge K K", ["kb", "merge", "{kb}", "{input}"], "kb", ""),
    ("kb merge of a byte copy", ["kb", "merge", "{kb}", "{input}"], "kb-copy", ".sqlite"),
    ("kb import K --kb K", ["kb", "import", "{input}", "--kb", "{kb}"], "kb", ""),
    ("kb import of a byte copy", ["kb", "import", "{input}", "--kb", "{kb}"], "kb-copy", ".sqlite"),
    ("kb export K --out K", ["kb", "export", "{kb}", "--out", "{input}"], "kb", ""),
    (
        "--journal is the KB",
        ["simulate", "{site}", "--teacher", "{teacher}", "--kb", "{kb}", "--journal", "{input}"],
        "kb",
        "",
    ),
    ("--log is the KB", ["simulate", "{site}", "--teacher", "{teacher}", "--log", "{kb}"], "", ""),
    ("resume a KB", ["resume", "{input}"], "kb", ""),
    ("resume an empty journal", ["resume", "{input}"], "", ".journal"),
    ("serve --port 99999", ["serve", "{site}", "--kb", "{kb}", "--port", "99999"], "", ""),
)


def special_case(chooser: Chooser) -> Case:
    description, argv, special, suffix = pick(chooser, SPECIAL_INPUTS)
    json_flag = ["--json"] if argv[0] == "simulate" and chooser.integer(0, 1) else []
    return Case("special", argv + json_flag, b"", suffix, description, special=special, slow=True)


def slow_case(chooser: Chooser, seeds: Seeds, kind: str) -> Case:
    """A mutated IFC for ``bim validate`` or a mutated site for the MuJoCo twin."""
    base = fuzzing.make_case(chooser, seeds, "ifc" if kind == "ifc-validate" else "site-yaml")
    json_flag = ["--json"] if "--json" in base.argv_template else []
    if kind == "ifc-validate":
        argv = ["bim", "validate", "{input}", *json_flag]
        return dataclasses.replace(base, kind=kind, argv_template=argv, slow=True)
    argv = ["simulate", "{input}", "--teacher", "{teacher}", "--kb", "{kb}", "--twin", "mujoco"]
    return dataclasses.replace(base, kind=kind, argv_template=argv + json_flag, slow=True)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(fuzzing.ROOT / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MUJOCO_GL", "egl")
    env.pop("APPRENTICE_DEBUG", None)
    return env


def run_cli(case: Case, seeds: Seeds, *, timeout: float = 120.0) -> Result:
    """Run ``case`` as the real command line, killed (its whole process group) after
    ``timeout`` seconds; classified as :func:`fuzzing_run.run_case` does."""
    folder = Path(tempfile.mkdtemp(prefix="fuzz-cli-", dir=seeds.root))
    try:
        kb = folder / "kb.sqlite"
        assert seeds.kb is not None
        shutil.copyfile(seeds.kb, kb)
        values = materialize(case, folder, kb)
        argv = [part.format(**values) for part in case.argv_template]
        kb_before = kb_summary(kb)  # (reading may leave -wal/-shm files: before the snapshot)
        before = _snapshot(folder)
        started = time.perf_counter()
        process = subprocess.Popen(
            [sys.executable, "-m", "apprentice.cli", *argv],
            env=_env(),
            cwd=folder,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        hung = False
        try:
            stdout, stderr = process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            hung = True
            os.killpg(process.pid, signal.SIGKILL)
            stdout, stderr = process.communicate()
        seconds = time.perf_counter() - started
        code = process.returncode
        return classify(
            case,
            argv,
            code,
            stdout,
            stderr,
            seconds,
            hung=hung,
            escaped="",
            changed=changed_files(before, _snapshot(folder)) if code == 2 else [],
            lost=lambda: data_lost(case, argv, kb_before, kb_summary(kb), folder),
        )
    finally:
        shutil.rmtree(folder, ignore_errors=True)


# -- the corpus ---------------------------------------------------------------------------
def case_id(case: Case) -> str:
    digest = hashlib.sha256(case.content)
    digest.update(json.dumps([case.argv_template, case.special, case.suffix]).encode())
    return f"{case.kind}-{digest.hexdigest()[:12]}"


def save_case(
    case: Case, result: Result | None, corpus: Path = CORPUS, *, expect: str = "", why: str = ""
) -> Path:
    """Keep a failing case (its input and how to run it) in the corpus; returns its folder."""
    folder = corpus / case_id(case)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"input{case.suffix or '.bin'}").write_bytes(case.content)
    meta = {
        "kind": case.kind,
        "description": case.description,
        "argv": case.argv_template,
        "suffix": case.suffix,
        "special": case.special,
        "slow": case.slow,
        "failed_as": result.outcome if result is not None else why,
        "reason": result.reason[:500] if result is not None else "",
        # the outcome the replay insists on ("": any of accepted, refused, fault)
        "expect": expect,
    }
    (folder / "case.json").write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
    return folder


def load_corpus(corpus: Path = CORPUS) -> list[tuple[Case, str]]:
    """Every case kept in the corpus, in name order, with the outcome it must have
    ("" when any clean one will do)."""
    cases = []
    for meta_path in sorted(corpus.glob("*/case.json")):
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        data = meta_path.parent / f"input{meta['suffix'] or '.bin'}"
        case = Case(
            str(meta["kind"]),
            list(meta["argv"]),
            data.read_bytes() if data.is_file() else b"",
            str(meta["suffix"]),
            str(meta["description"]),
            special=str(meta.get("special", "")),
            slow=bool(meta.get("slow", False)),
        )
        cases.append((case, str(meta.get("expect", ""))))
    return cases
