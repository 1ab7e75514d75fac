"""The GIL is released while the solver runs: other Python threads go on, and two solves in two
threads overlap."""

import threading
import time

import epiflow


def test_python_threads_run_during_a_solve(frames):
    a, b, _, _ = frames
    ticks = 0
    stop = threading.Event()

    def count():
        nonlocal ticks
        while not stop.is_set():
            ticks += 1

    t = threading.Thread(target=count)
    t.start()
    try:
        t0 = time.perf_counter()
        before = ticks
        epiflow.flow(a, b, threads=1)
        during = ticks - before
        seconds = time.perf_counter() - t0
    finally:
        stop.set()
        t.join()
    # Held, the GIL would let the counter run only between the solve's Python calls: a handful
    # of ticks. Released, it runs all along (tens of millions a second on this kind of machine).
    assert during > 100_000 * seconds, f"{during} ticks in {seconds:.2f} s"


def test_two_threads_take_less_than_twice_one(frames):
    a, b, _, _ = frames
    solve = lambda: epiflow.flow(a, b, threads=1)
    solve()  # the built-in network decoded once, outside the timing
    t0 = time.perf_counter()
    solve()
    one = time.perf_counter() - t0
    threads = [threading.Thread(target=solve) for _ in range(2)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    two = time.perf_counter() - t0
    # A solve that held the GIL would make the two run one after the other: 2× one.
    assert two < 1.8 * one, f"one solve {one:.2f} s, two in two threads {two:.2f} s"
