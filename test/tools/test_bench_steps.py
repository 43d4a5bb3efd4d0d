"""bench/bench_steps.py's reading of callgrind's dumps (not the valgrind run itself).

The dumps are written as callgrind 3.19 writes them with ``--separate-threads=yes`` and a
``callgrind_control -d`` dump: ``<out>.<pid>.<dump>-<thread>`` for the requested dump and
``<out>.<pid>-<thread>`` for the one at exit.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ..bench_scripts import load


def _dump(path: Path, summary: int, thread: int) -> None:
    path.write_text(
        "# callgrind format\nversion: 1\ncreator: callgrind-3.19.0\npid: 4242\n"
        f"cmd:  python bench/bench_steps.py\npart: 1\nthread: {thread}\n\n"
        "desc: Timerange: Basic block 0 - 99\nevents: Ir\n"
        f"summary: {summary}\n\nfl=(1) ceval.c\nfn=(1) _PyEval_EvalFrameDefault\n0 {summary}\n"
        f"totals: {summary}\n"
    )


def test_the_main_threads_dump_of_the_measured_window_is_read(tmp_path):
    bench = load("bench_steps")
    _dump(tmp_path / "cg.4242.1-01", 690_000_000, 1)  # the measured window, main thread
    _dump(tmp_path / "cg.4242.1-02", 13_586, 2)  # another thread in the window
    _dump(tmp_path / "cg.4242-01", 12_000, 1)  # the dump at exit: after the window
    _dump(tmp_path / "cg.4243", 0, 1)  # a child process
    found = bench.main_thread_dump(tmp_path)
    assert found.name == "cg.4242.1-01"
    assert bench.callgrind_summary(found) == 690_000_000


def test_a_missing_or_foreign_dump_is_an_error(tmp_path):
    bench = load("bench_steps")
    with pytest.raises(FileNotFoundError, match="one main-thread dump"):
        bench.main_thread_dump(tmp_path)
    (tmp_path / "cg.1.1-01").write_text("not a dump\n")
    with pytest.raises(ValueError, match="no summary line"):
        bench.callgrind_summary(tmp_path / "cg.1.1-01")
