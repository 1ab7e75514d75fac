"""The GIL is released while the solver runs: other Python threads go on, and a second solve runs
while the first does."""

import threading
import time

import numpy as np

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


def test_a_small_solve_ends_inside_a_long_one(frames):
    a, b, _, _ = frames
    # The long solve: the pair tiled 2×2 (640×480), about a second on one core. The small one:
    # a 64×48 corner, a hundredth of that.
    big_a, big_b = np.tile(a, (2, 2)), np.tile(b, (2, 2))
    small_a, small_b = np.ascontiguousarray(a[:48, :64]), np.ascontiguousarray(b[:48, :64])
    epiflow.flow(small_a, small_b, threads=1)  # the built-in network decoded once, before
    ended = []
    calling = threading.Event()

    def long():
        calling.set()
        epiflow.flow(big_a, big_b, threads=1)
        ended.append("long")

    t = threading.Thread(target=long)
    t.start()
    calling.wait()
    time.sleep(0.1)  # time for the long solve to enter the library
    epiflow.flow(small_a, small_b, threads=1)
    ended.append("small")
    t.join()
    # Had the long solve held the GIL, or a lock of the library's, the small one could only
    # start once it had ended. The order is not a time, so a loaded machine cannot fail it.
    assert ended == ["small", "long"], ended
