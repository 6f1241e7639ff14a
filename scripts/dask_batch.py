#!/usr/bin/python3
"""Batch text-to-motion over a Dask cluster: one motion file per prompt in one folder, with a manifest.

  python3 scripts/dask_batch.py --prompts prompts.txt|prompts.csv --out DIR
          [--scheduler tcp://HOST:PORT | --workers N [--threads T]] [--format bvh|npy] [--seconds S|auto] [--seed N]
          [--steps N] [--guidance G] [--model DIR] [--chunk K] [--retries R] [--timeout S]

Prompt files as for the add-on's batch.py (addon/moddm/prompt_file.py). Each worker loads the model once (a worker
plugin) and generates chunks of prompts; this process writes every file (temp + rename, so no half files, and the
workers need no shared folder) and DIR/manifest.csv (index, line, prompt, seconds, seed, file, status, worker,
error). A chunk whose task fails is retried, a lost worker's chunk is rescheduled on the others; re-running the
same command skips the prompts already written. Exit code: 0 all written, 1 some failed (listed), 2 bad input or
no cluster, 130 cancelled (Ctrl-C)."""
import argparse
import csv
import logging
import os
import sys
import threading
import time
import types
from concurrent.futures import CancelledError

import numpy as np
from distributed import Client, LocalCluster, WorkerPlugin, get_worker, wait

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ADDON_PACKAGE = os.path.join(ROOT, "addon", "moddm")
MANIFEST = "manifest.csv"
COLUMNS = ["index", "line", "prompt", "seconds", "seed", "file", "status", "worker", "error"]


def addon_modules():
    """The add-on's Blender-free modules (native, prompt_file). Its __init__ registers Blender classes, so a bare
    package object stands in for it."""
    if "moddm" not in sys.modules:
        package = types.ModuleType("moddm")
        package.__path__ = [ADDON_PACKAGE]
        sys.modules["moddm"] = package
    from moddm import native, prompt_file
    return native, prompt_file


class ModelPlugin(WorkerPlugin):
    """The model, loaded once per worker when it joins; the paths are the workers' (a shared or identical checkout)."""

    def __init__(self, addon_package, model_dir):
        self.addon_package, self.model_dir = addon_package, model_dir

    def setup(self, worker):
        if self.addon_package not in sys.path:
            sys.path.insert(0, self.addon_package)
        import _moddm
        self.lock = threading.Lock()  # one Generator is not for concurrent use (a worker may run several threads)
        # A worker's share of the cores: what its cluster gave it in OMP_NUM_THREADS (--threads), one otherwise.
        threads = os.environ.get("OMP_NUM_THREADS", "1")
        self.generator = _moddm.Generator(self.model_dir, threads=int(threads) if threads.isdigit() else 1)


def plugin_name(model_dir):
    """One plugin a model, so that clients of one scheduler with other models do not replace each other's."""
    return f"moddm-model:{model_dir}"


def generate_chunk(jobs, model_dir, steps, guidance):
    """[(index, prompt, seconds, seed)] -> [(index, features (frames, 263) or None, error, worker)]. A prompt the
    model refuses is a result (retrying it elsewhere would fail the same); anything else fails the task."""
    worker = get_worker()
    plugin = worker.plugins[plugin_name(model_dir)]
    if not hasattr(plugin, "generator"):
        raise RuntimeError(f"the model did not load on {worker.address} (see its log)")
    results = []
    with plugin.lock:
        for index, prompt, seconds, seed in jobs:
            try:
                features = plugin.generator.generate(prompt, seconds=seconds, seed=seed, steps=steps,
                                                     guidance=guidance)[0]
                results.append((index, features, "", worker.address))
            except (RuntimeError, ValueError) as error:
                results.append((index, None, str(error), worker.address))
    return results


def plan(jobs, fmt, prompt_file):
    """One manifest row per prompt (status '' = to do); rows whose values do not parse are failed already."""
    rows = []
    for index, (line, name, prompt, seconds, seed) in enumerate(jobs, start=1):
        row = dict(index=index, line=line, prompt=prompt, seconds=seconds, seed=seed,
                   file=f"{prompt_file.file_name(index, name, prompt)}.{fmt}", status="", worker="", error="")
        try:  # an empty prompt is generated unconditionally, as in batch.py; the manifest keeps "%g" seconds or auto
            row["seconds"] = "auto" if prompt_file.lengths_from_text(seconds) else f"{float(seconds):g}"
            row["seed"] = int(seed)
        except ValueError:
            row.update(status="failed", error=f"duration '{seconds}' or seed '{seed}' is not a number")
        rows.append(row)
    return rows


def resume(rows, out):
    """Marks the rows an earlier run wrote (same file, prompt, duration and seed, and the file is there) as done."""
    path = os.path.join(out, MANIFEST)
    if not os.path.isfile(path):
        return 0
    with open(path, newline="", encoding="utf-8") as f:
        done = {(r["file"], r["prompt"], r["seconds"], r["seed"]): r for r in csv.DictReader(f) if r["status"] == "ok"}
    skipped = 0
    for row in rows:
        earlier = done.get((row["file"], row["prompt"], str(row["seconds"]), str(row["seed"])))
        if not row["status"] and earlier and os.path.isfile(os.path.join(out, row["file"])):
            row.update(status="ok", worker=earlier["worker"])
            skipped += 1
    return skipped


def write_atomically(path, write):
    """write(temporary path) then rename it over `path`: a reader (or a re-run) sees the whole file or none."""
    folder, name = os.path.split(path)
    temporary = os.path.join(folder, f".{name}.{os.getpid()}.tmp")
    try:
        write(temporary)
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)


def write_manifest(rows, out):
    def write(path):
        with open(path, "w", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, COLUMNS)
            writer.writeheader()
            writer.writerows(dict(r, status=r["status"] or "not run") for r in rows)
    write_atomically(os.path.join(out, MANIFEST), write)


def write_motion(path, features, fmt, native):
    """The files `moddm generate` writes: .npy raw features, .bvh the reference skeleton."""
    if fmt == "npy":
        def write(temporary):
            with open(temporary, "wb") as f:
                np.save(f, np.ascontiguousarray(features, dtype=np.float32))
    else:
        def write(temporary):
            native.require("write_reference_bvh")(temporary, native.features_to_joints(features), native.require("FPS"))
    write_atomically(path, write)


def connect(args):
    """(client, local cluster or None); OSError / TimeoutError / ValueError when there is no usable cluster."""
    if args.scheduler:
        try:
            client = Client(args.scheduler, timeout=args.timeout)
        except ValueError as error:
            raise ValueError(f"bad scheduler address '{args.scheduler}' (want tcp://HOST:PORT): {error}") from None
        try:
            client.wait_for_workers(1, timeout=args.timeout)
        except (OSError, TimeoutError):
            client.close()
            raise TimeoutError(f"no worker joined {args.scheduler} within {args.timeout:g} s") from None
        return client, None
    # dashboard_address ":0": any free port for its HTTP server, so that batches side by side do not collide.
    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=logging.ERROR, env={"OMP_NUM_THREADS": str(args.threads)})
    return Client(cluster, timeout=args.timeout), cluster


def _duration(seconds):
    seconds = int(round(seconds))
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"


def run(client, rows, args, native):
    """Submits the to-do rows in chunks and writes results as they come; returns (prompts done, seconds)."""
    todo = [r for r in rows if not r["status"]]
    by_index = {r["index"]: r for r in todo}
    chunks = [todo[i:i + args.chunk] for i in range(0, len(todo), args.chunk)]
    futures = {client.submit(generate_chunk, [(r["index"], r["prompt"], (r["seconds"] if r["seconds"] == "auto" else float(r["seconds"])), r["seed"]) for r in chunk],
                             args.model, args.steps, args.guidance, retries=args.retries, pure=False): chunk
               for chunk in chunks}
    pending, done, started = set(futures), 0, time.perf_counter()
    workers, alone_since, last_manifest = set(client.scheduler_info()["workers"]), None, 0.0
    while pending:
        try:
            finished, pending = wait(pending, timeout=1.0, return_when="FIRST_COMPLETED")
        except TimeoutError:  # nothing finished this second
            finished = set()
        for future in finished:
            try:
                results = future.result()
            except CancelledError:  # the scheduler is gone: the whole batch stops, no prompt failed
                raise
            except Exception as error:
                if future.status != "error":  # it finished, but the scheduler went before its result came back
                    raise CancelledError(future.key) from error
                # the task failed on every try, or killed too many workers (KilledWorker)
                results = [(r["index"], None, f"{type(error).__name__}: {error}", "") for r in futures[future]]
            for index, features, error, worker in results:
                row = by_index[index]
                if features is not None:
                    write_motion(os.path.join(args.out, row["file"]), features, args.format, native)
                row.update(status="ok" if features is not None else "failed", worker=worker, error=error)
                done += 1
                rate = done / (time.perf_counter() - started)
                what = row["file"] if features is not None else f"FAILED: {error}"
                print(f"[{done}/{len(todo)}] line {row['line']} '{row['prompt']}': {what} ({worker or 'no worker'}); "
                      f"ETA {_duration((len(todo) - done) / rate)}", flush=True)
            del futures[future]
        now = time.perf_counter()
        if finished and now - last_manifest > 1.0:  # a killed client leaves a manifest at most a second old
            write_manifest(rows, args.out)
            last_manifest = now
        current = set(client.scheduler_info()["workers"])
        for address in sorted(workers - current):
            print(f"moddm dask-batch: worker {address} left ({len(current)} remain); its chunk is rescheduled",
                  flush=True)
        workers = current
        alone_since = None if workers else alone_since or now
        if alone_since is not None and now - alone_since > args.timeout:
            raise TimeoutError(f"no workers left for {args.timeout:g} s")
    return done, time.perf_counter() - started


def main(argv):
    parser = argparse.ArgumentParser(prog="scripts/dask_batch.py", description=__doc__.split("\n")[0])
    parser.add_argument("--prompts", required=True)
    parser.add_argument("--out", required=True)
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--scheduler", help="a running scheduler, tcp://HOST:PORT")
    where.add_argument("--workers", type=int, default=1, help="a local cluster of N worker processes (default 1)")
    # More LibTorch threads than free cores make every worker spin-wait: one a worker, one worker a core.
    parser.add_argument("--threads", type=int, default=1, help="LibTorch threads of each local worker (default 1)")
    parser.add_argument("--format", default="bvh", choices=["bvh", "npy"])
    parser.add_argument("--seconds", default="4", help="a duration, or auto: each clause as long as the text asks "
                        "(a model that reads sentences)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=None, help="default: all of the model's")
    parser.add_argument("--guidance", type=float, default=None, help="default: the model's tuned scale")
    parser.add_argument("--model", default=os.path.join(ROOT, "models", "default"),
                        help="the model directory, as the workers see it")
    parser.add_argument("--chunk", type=int, default=4, help="prompts per task (default 4)")
    parser.add_argument("--retries", type=int, default=2, help="tries again of a failed chunk (default 2)")
    parser.add_argument("--timeout", type=float, default=30.0,
                        help="seconds to wait for the scheduler, a first worker, or any worker left (default 30)")
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:
        return stop.code
    if args.workers < 1 or args.threads < 1 or args.chunk < 1 or args.retries < 0 or args.timeout <= 0:
        print("moddm dask-batch: --workers, --threads and --chunk must be at least 1, --retries at least 0, "
              "--timeout positive", file=sys.stderr)
        return 2
    native, prompt_file = addon_modules()
    args.model = os.path.abspath(os.path.expanduser(args.model))
    try:
        jobs = prompt_file.read_prompts(args.prompts, args.seconds, args.seed)
        if not jobs:
            raise native.ModdmError(f"no prompts in '{args.prompts}' (one a line, or CSV rows "
                                    "prompt,seconds,seed,name)")
        if not args.scheduler and not os.path.isdir(args.model):
            raise native.ModdmError(f"no model directory at '{args.model}'")
        native.module()
    except native.ModdmError as error:
        print(f"moddm dask-batch: {error}", file=sys.stderr)
        return 2
    rows = plan(jobs, args.format, prompt_file)
    skipped = resume(rows, args.out)
    if skipped:
        print(f"moddm dask-batch: {skipped} of {len(rows)} prompts already written in {args.out}, skipped", flush=True)
    todo = sum(not r["status"] for r in rows)

    code, client, cluster, started = 0, None, None, False
    try:
        if todo:
            client, cluster = connect(args)
            try:
                client.register_worker_plugin(ModelPlugin(ADDON_PACKAGE, args.model), name=plugin_name(args.model))
            except Exception as error:  # whatever the workers' model loading raised, brought back by Dask
                raise RuntimeError(f"the workers could not load the model '{args.model}': {error}") from None
            os.makedirs(args.out, exist_ok=True)
            started = True
            print(f"moddm dask-batch: {todo} prompts on {len(client.nthreads())} workers ({client.scheduler.address}), "
                  f"chunks of {args.chunk}", flush=True)
            done, elapsed = run(client, rows, args, native)
            print(f"moddm dask-batch: generated {done} in {elapsed:.1f} s ({done / elapsed:.2f} prompts/s)")
    except KeyboardInterrupt:
        print("moddm dask-batch: cancelled; the files written so far are kept and a re-run resumes", file=sys.stderr)
        code = 130
    except (OSError, TimeoutError, ValueError, RuntimeError) as error:  # no scheduler, no workers, model not loaded
        print(f"moddm dask-batch: {error}", file=sys.stderr)
        code = 2
    except CancelledError:
        print("moddm dask-batch: the scheduler dropped the batch (it stopped, or the connection to it was lost); "
              "a re-run resumes", file=sys.stderr)
        code = 2
    finally:
        if started or not todo:
            os.makedirs(args.out, exist_ok=True)
            write_manifest(rows, args.out)
        if client is not None:
            if code:  # its teardown logs the reconnecting it gives up as errors; the line above said what happened
                logging.disable(logging.ERROR)
            client.close()
        if cluster is not None:
            cluster.close()
    if code == 2 and not started:
        return code
    failed = [r for r in rows if r["status"] == "failed"]
    written = sum(r["status"] == "ok" for r in rows)
    print(f"moddm dask-batch: {written} written ({skipped} from before), {len(failed)} failed, "
          f"{len(rows) - written - len(failed)} not run -> {os.path.join(args.out, MANIFEST)}")
    for row in failed:
        print(f"  failed: line {row['line']} '{row['prompt']}': {row['error']}")
    return code or (1 if failed else 0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
