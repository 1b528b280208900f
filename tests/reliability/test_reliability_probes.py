"""Every probe of the catalogue (tests/reliability/probes.py) ends in a clear error or correct behaviour.

Config, message and data-safety probes run in-process (fast); of the CLI probes the quick ones run as real
subprocesses (exit code 2, one error line, no traceback); the slow ones (an episode, a model load) run in
test_reliability_cli.py or only in the probe script.
"""

from __future__ import annotations

import pytest

from tests.reliability import probes as P

IN_PROCESS = [*P.config_probes(), *P.message_probes(), *[p for p in P.data_probes() if not p.slow
                                                          and not p.command.startswith("kill")]]


@pytest.mark.parametrize("probe", IN_PROCESS, ids=[p.name for p in IN_PROCESS])
def test_probe(probe: P.Probe) -> None:
    result = probe.run()
    if result.outcome == P.PENDING:
        pytest.skip(result.message)
    assert result.outcome in P.GOOD, f"{probe.command}: {result.outcome}: {result.message}"


@pytest.fixture(scope="module")
def scratch():
    s = P.Scratch()
    yield s
    s.close()


# A few CLI probes as real processes (each ~1-2 s: the interpreter and argparse, no simulation).
SUBPROCESS = ["skills eval --episodes 0", "datagen --models-dir missing", "datagen --out on a read-only dir",
              "vask run --episodes-out is a directory", "datagen --config invalid YAML",
              "dataset build --manifest not JSON", "dataset build: kept entry without bag", "policy train --epochs 0"]


@pytest.mark.parametrize("name", SUBPROCESS)
def test_cli_probe_subprocess(scratch: P.Scratch, name: str) -> None:
    probe = next(p for p in P.cli_probes(scratch) if p.name == name)
    result = probe.run()
    assert result.outcome == P.CLEAR, f"{probe.command}: {result.outcome}: {result.message}"


def test_catalogue_has_at_least_60_probes(scratch: P.Scratch) -> None:
    probed = [p for p in P.all_probes(scratch) if not p.command.startswith("kill -9")]
    assert len(probed) >= 60


def test_markdown_table_counts(scratch: P.Scratch) -> None:
    rows = [(P.Probe("a", "config", "x", lambda: P.Result(P.CLEAR, "m")), P.Result(P.CLEAR, "m|n"), 0.0),
            (P.Probe("b", "cli", "y", lambda: P.Result(P.SILENT, "")), P.Result(P.SILENT, "accepted"), 0.0)]
    text = P.markdown(rows, "cmd")
    assert "| 1 | a | `x` | clear error | m\\|n |" in text
    assert "clear errors 1" in text and "silent acceptances 1" in text
