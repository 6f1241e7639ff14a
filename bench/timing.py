"""Timing shared by the benchmarks."""
import statistics
import time


def timings(runs, work):
    """`runs` wall-clock timings of work(), in seconds."""
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return times


def best_of(runs, work):
    """The shortest of `runs` timings of work(), in seconds."""
    return min(timings(runs, work))


def median_of(runs, work):
    """The median of `runs` timings of work(), in seconds: steadier than the best on a shared machine."""
    return statistics.median(timings(runs, work))
