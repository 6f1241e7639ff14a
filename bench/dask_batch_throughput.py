"""Batch generation throughput over Dask (scripts/dask_batch.py): 40 prompts of 2-4 s at 25 steps with the shipped
model, on a local cluster of 1 and of 2 workers (one LibTorch thread each), against one process generating the
same prompts in a loop without Dask. prompts/s counts generation and writing, from the first task submitted to
the last file written; wall s adds starting the cluster and loading the model on every worker.
Run: /usr/bin/python3 bench/dask_batch_throughput.py [--prompts 40] [--workers 1,2] [--rounds 2]"""
import argparse
import csv
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))
from test_dask_batch import ENV, SCRIPT, MODEL, prompt_csv  # noqa: E402


def in_process(prompts):
    """One Generator in a child process with the workers' one thread: Dask's cost is the difference."""
    code = ("import csv, sys, time\n"
            f"sys.path.insert(0, {os.path.join(ROOT, 'addon', 'moddm')!r})\n"
            "import _moddm\n"
            f"g = _moddm.Generator({MODEL!r}, threads=1)\n"
            f"rows = list(csv.DictReader(open({prompts!r})))\n"
            "start = time.perf_counter()\n"
            "for r in rows:\n"
            "    g.generate(r['prompt'], seconds=float(r['seconds']), seed=int(r['seed']), steps=25)\n"
            "print(len(rows) / (time.perf_counter() - start))\n")
    return float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                env=ENV).stdout)


def on_cluster(prompts, workers, out):
    begin = time.perf_counter()
    result = subprocess.run([sys.executable, SCRIPT, "--prompts", prompts, "--out", out, "--workers", str(workers),
                             "--steps", "25"], capture_output=True, text=True, env=ENV)
    wall = time.perf_counter() - begin
    found = re.search(r"generated (\d+) in [\d.]+ s \(([\d.]+) prompts/s\)", result.stdout)
    if result.returncode != 0 or not found:
        sys.exit(f"dask_batch.py with {workers} workers failed:\n{result.stdout}\n{result.stderr}")
    with open(os.path.join(out, "manifest.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == int(found.group(1)) and all(r["status"] == "ok" for r in rows), "incomplete manifest"
    return float(found.group(2)), wall, len({r["worker"] for r in rows})


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--prompts", type=int, default=40)
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of every setting in turn; the median is shown")
    args = parser.parse_args()
    folder = tempfile.mkdtemp(prefix="moddm_dask_bench_")
    prompts = prompt_csv(os.path.join(folder, "prompts.csv"), args.prompts)
    workers = [int(w) for w in args.workers.split(",")]
    print(f"{args.prompts} prompts, 2-4 s, 25 steps; {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f} at the start")
    # Settings take turns, so that a change in the machine's other load reaches all of them alike.
    loop, cluster = [], {w: [] for w in workers}
    for round_ in range(args.rounds):
        loop.append(in_process(prompts))
        for w in workers:
            cluster[w].append(on_cluster(prompts, w, os.path.join(folder, f"out{w}_{round_}")))
    print(f"{'':>22} {'prompts/s':>10} {'wall s':>8} {'workers used':>13}   prompts/s of each round")
    print(f"{'in-process loop':>22} {statistics.median(loop):>10.2f} {'':>8} {'':>13}   "
          + " ".join(f"{r:.2f}" for r in loop))
    for w, runs in cluster.items():
        rates = [r for r, _, _ in runs]
        print(f"{f'local cluster, {w}':>22} {statistics.median(rates):>10.2f} "
              f"{statistics.median([t for _, t, _ in runs]):>8.1f} {min(u for _, _, u in runs):>13}   "
              + " ".join(f"{r:.2f}" for r in rates))
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
