"""Every input that ever failed the fuzz suite, replayed: tests/fuzz_corpus/.

``benchmarks/fuzz.py`` adds each failing case there (``case.json``: the command line,
the kind of input, how it failed; beside it the input itself); the inputs issue 24
found (devices and FIFOs that blocked, self merges that doubled a KB, a KB taken for
a journal, a fastener without its property set, a placement cycle, a NUL in a name)
are there from the start. Each must now end cleanly (accepted, refused with one line
and nothing changed, or a one-line fault), and as its ``expect`` says where it says.
Slow and hostile cases run as the real CLI in a subprocess with a time limit.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

import fuzzing
import fuzzing_cli

CASES = fuzzing_cli.load_corpus()


@pytest.fixture(scope="module")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> Iterator[fuzzing.Seeds]:
    yield fuzzing.make_seeds(tmp_path_factory.mktemp("corpus"))


def test_the_corpus_holds_the_issue_24_inputs() -> None:
    described = {case.description for case, _ in CASES}
    for needed in ("kb merge K K", "/dev/zero as teacher", "resume a KB", "serve --port 99999"):
        assert needed in described
    assert len(CASES) >= 25


@pytest.mark.parametrize(
    ("case", "expect"), CASES, ids=[f"{c.kind}:{c.description}" for c, _ in CASES]
)
def test_a_corpus_case_now_ends_cleanly(
    case: fuzzing.Case, expect: str, seeds: fuzzing.Seeds
) -> None:
    result = fuzzing.run_case(case, seeds, timeout=60.0)
    assert result.ok, (
        f"{result.outcome}: {result.reason}\nargv {case.argv_template}\n"
        f"stderr {result.stderr[:2000]}"
    )
    if expect:
        assert result.outcome == expect, (result.outcome, result.stderr[:500])
