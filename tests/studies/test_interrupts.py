"""Ctrl-C and SIGTERM in the journaled campaigns: raised at once, except inside ``held``, where
they wait for the block's end, so a finished run is journaled and counted together."""
from __future__ import annotations

import json
import os
import signal
import time

import pytest

from vsgen.studies import sweep_run
from vsgen.studies.interrupts import EXIT_CODES, Terminated, interrupts
from vsgen.studies.sweep import sweep_main


def _signal_self(signum: int) -> None:
    os.kill(os.getpid(), signum)
    time.sleep(2)          # the handler runs in here, at the latest


def test_outside_held_the_signals_raise_at_once_and_the_handlers_are_restored():
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    for signum, exc in ((signal.SIGTERM, Terminated), (signal.SIGINT, KeyboardInterrupt)):
        t0 = time.monotonic()
        with pytest.raises(exc), interrupts():
            _signal_self(signum)
        assert time.monotonic() - t0 < 1.5
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    assert EXIT_CODES[Terminated] == 143 and EXIT_CODES[KeyboardInterrupt] == 130


def test_inside_held_a_signal_waits_for_the_end_of_the_block():
    done: list[str] = []
    with interrupts() as guard, pytest.raises(Terminated):
        with guard.held():
            _signal_self(signal.SIGTERM)
            done.append("journaled")
            done.append("counted")
    assert done == ["journaled", "counted"]


def test_a_second_signal_inside_held_is_raised_at_once():
    """So that a block that hangs (a long finish) can still be left, and a SIGTERM after a
    Ctrl-C gives SIGTERM's exit code."""
    done: list[str] = []
    with interrupts() as guard, pytest.raises(Terminated):
        with guard.held():
            _signal_self(signal.SIGINT)
            done.append("first deferred")
            _signal_self(signal.SIGTERM)
            done.append("never")
    assert done == ["first deferred"]


@pytest.mark.integration
def test_sigterm_while_a_run_is_journaled_leaves_a_summary_that_counts_it(tmp_path,
                                                                         monkeypatch, capsys):
    """The signal lands just after the journal line is written (seen as a summary one run
    short of its journal)."""
    append = sweep_run.Journal.append

    def signalled_append(self: sweep_run.Journal, rec: dict) -> None:
        append(self, rec)
        _signal_self(signal.SIGTERM)

    monkeypatch.setattr(sweep_run.Journal, "append", signalled_append)
    monkeypatch.setitem(__import__("sys").modules, "distributed", None)   # local processes
    out = tmp_path / "s"
    rc = sweep_main(["S1", "--runs", "3", "--T", "0.3", "--workers", "1", "--no-progress",
                     "--out", str(out)])
    assert rc == 143 and "terminated (SIGTERM)" in capsys.readouterr().err
    lines = (out / "results.jsonl").read_text().splitlines()
    summary = json.loads((out / "summary.json").read_text())
    assert len(lines) == 1 and summary["runs"] == 1 and summary["complete"] is False


def test_the_command_line_turns_an_unreported_signal_into_its_exit_code(monkeypatch, capsys):
    """A command that lets Terminated or KeyboardInterrupt through (as ``report`` does from its
    Monte Carlo section) exits 143 / 130 with one line, not a traceback."""
    import types

    from vsgen import cli
    for exc, code, word in ((Terminated, 143, "terminated"), (KeyboardInterrupt, 130, "interrupted")):
        def stopped(argv: list[str], exc: type[BaseException] = exc) -> int:
            raise exc
        module = types.ModuleType("vsgen_fake_command")
        module.main = stopped           # type: ignore[attr-defined]
        monkeypatch.setitem(__import__("sys").modules, "vsgen_fake_command", module)
        monkeypatch.setitem(cli.COMMANDS, "fake", ("vsgen_fake_command", "main", ""))
        assert cli.main(["fake"]) == code and word in capsys.readouterr().err


@pytest.mark.integration
def test_sigterm_while_the_finished_campaign_is_summarised_marks_it_incomplete(
        tmp_path, monkeypatch, capsys):
    """The last figures were being drawn: the summary must not say complete while the command
    says terminated (seen in review: complete true, the figures missing, exit 143)."""
    from vsgen.studies import sweep
    draw, calls = sweep.write_figures, []

    def signalled_draw(*a, **k):
        calls.append(1)
        if len(calls) == 1:
            _signal_self(signal.SIGTERM)
        return draw(*a, **k)

    monkeypatch.setattr(sweep, "write_figures", signalled_draw)
    monkeypatch.setitem(__import__("sys").modules, "distributed", None)
    out = tmp_path / "s"
    rc = sweep_main(["S1", "--runs", "2", "--T", "0.3", "--workers", "1", "--no-progress",
                     "--out", str(out)])
    assert rc == 143 and "summarised as incomplete" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["runs"] == 2 and len(calls) == 2
