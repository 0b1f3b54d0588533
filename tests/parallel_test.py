"""Threads for independent compiled runs: the count, the order of results, errors."""
import threading
import time

import pytest

from symmotor.util import parallel


def test_threads_follow_the_environment(monkeypatch):
    monkeypatch.setenv("SYMMOTOR_THREADS", "3")
    assert parallel.threads() == 3
    for bad in ("0", "-2", "two", ""):
        monkeypatch.setenv("SYMMOTOR_THREADS", bad)
        with pytest.raises(ValueError, match=f"SYMMOTOR_THREADS={bad!r}"):
            parallel.threads()
    monkeypatch.delenv("SYMMOTOR_THREADS")
    assert parallel.threads() >= 1


def test_thread_map_keeps_order_and_runs_side_by_side(monkeypatch):
    monkeypatch.setenv("SYMMOTOR_THREADS", "2")
    names = []

    def slow(x):
        names.append(threading.current_thread().name)
        time.sleep(0.05 * (3 - x))  # the first item finishes last
        return 10 * x
    assert parallel.thread_map(slow, range(3)) == [0, 10, 20]
    assert len(set(names)) == 2
    monkeypatch.setenv("SYMMOTOR_THREADS", "1")
    names.clear()
    assert parallel.thread_map(slow, range(3)) == [0, 10, 20]
    assert set(names) == {threading.current_thread().name}


def test_thread_map_raises_the_first_error_after_all_finished(monkeypatch):
    monkeypatch.setenv("SYMMOTOR_THREADS", "2")
    done = []

    def work(x):
        if x == 0:
            raise ValueError("item 0 failed")
        time.sleep(0.05)
        done.append(x)
    with pytest.raises(ValueError, match="item 0 failed"):
        parallel.thread_map(work, range(3))
    assert sorted(done) == [1, 2]
