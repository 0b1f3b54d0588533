"""Threads for independent compiled runs: the count, the order of results, errors."""
import threading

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
    names, done = [], []
    met = threading.Barrier(2, timeout=120)   # the timeouts are guards against a hang
    second_done = threading.Event()

    def meet(x):
        names.append(threading.current_thread().name)
        if x < 2:
            met.wait()                        # items 0 and 1 run at the same time
        if x == 0:
            assert second_done.wait(120)      # the first item finishes after the second
        done.append(x)
        if x == 1:
            second_done.set()
        return 10 * x
    assert parallel.thread_map(meet, range(3)) == [0, 10, 20]
    assert len(set(names)) == 2 and done.index(1) < done.index(0)
    monkeypatch.setenv("SYMMOTOR_THREADS", "1")
    names.clear()

    def plain(x):
        names.append(threading.current_thread().name)
        return 10 * x
    assert parallel.thread_map(plain, range(3)) == [0, 10, 20]
    assert set(names) == {threading.current_thread().name}


def test_thread_map_raises_the_first_error_after_all_finished(monkeypatch):
    monkeypatch.setenv("SYMMOTOR_THREADS", "2")
    done, failed = [], threading.Event()

    def work(x):
        if x == 0:
            failed.set()
            raise ValueError("item 0 failed")
        assert failed.wait(timeout=120)       # these finish after the failure
        done.append(x)
    with pytest.raises(ValueError, match="item 0 failed"):
        parallel.thread_map(work, range(3))
    assert sorted(done) == [1, 2]
