"""Timing shared by the benchmarks."""
import time


def best_of(runs, work):
    """The shortest of `runs` timings of work(), in seconds."""
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return min(times)
