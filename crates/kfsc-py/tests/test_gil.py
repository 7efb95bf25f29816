"""Long calls release the GIL: another Python thread runs while the core works."""

from __future__ import annotations

import threading
import time
from typing import Callable

import kfsc


def longest_pause_of_another_thread(call: Callable[[], object]) -> tuple[float, float]:
    """(the longest pause of a spinning thread during `call`, the call's duration).

    A thread that cannot take the GIL is paused for the whole of a call that holds it; with
    the GIL released it keeps running (pauses of a few milliseconds at most)."""
    state = {"last": 0.0, "pause": 0.0}
    stop = threading.Event()
    started = threading.Event()

    def spin() -> None:
        state["last"] = time.perf_counter()
        started.set()
        while not stop.is_set():
            now = time.perf_counter()
            state["pause"] = max(state["pause"], now - state["last"])
            state["last"] = now

    thread = threading.Thread(target=spin)
    thread.start()
    started.wait()
    time.sleep(0.01)
    state["pause"] = 0.0
    start = time.perf_counter()
    call()
    duration = time.perf_counter() - start
    stop.set()
    thread.join()
    return state["pause"], duration


def test_the_pause_measure_sees_a_call_that_holds_the_gil() -> None:
    data = b"ab" * 200_000_000
    pause, duration = longest_pause_of_another_thread(lambda: data.count(b"b"))
    assert duration > 0.05 and pause > 0.9 * duration


def test_long_calls_release_the_gil(paper: kfsc.InnovationsModel) -> None:
    y = paper.simulate(2_000_000, seed=1)
    fir = kfsc.robust_filter(kfsc.identify(y[:5000], order=3), horizon=30)
    for call in [lambda: fir.predict(y), lambda: paper.simulate(10_000_000, seed=2)]:
        pause, duration = longest_pause_of_another_thread(call)
        assert duration > 0.05 and pause < 0.5 * duration, (pause, duration)
