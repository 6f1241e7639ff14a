"""scripts/dask_batch.py on real Dask clusters with the shipped model: a local cluster of 2 workers, and a
dask-scheduler with 2 dask-workers of which one is killed midway."""
import csv
import glob
import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("distributed")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "dask_batch.py")
MODEL = os.path.join(ROOT, "models", "default")
ACTIONS = ["walks forward", "runs", "raises both hands", "waves with the right hand", "turns left", "walks backwards",
           "bows", "dances"]  # all common in the shipped model's captions
SECONDS = [2.0, 2.4, 3.2, 4.0]  # whole 4-frame tokens, so each file has seconds * 20 frames
# One LibTorch thread a process: the machine's other work must not make the workers spin-wait.
ENV = dict(os.environ, OMP_NUM_THREADS="1")


def batch(*args, timeout=300):
    return subprocess.run([sys.executable, SCRIPT, *args], capture_output=True, text=True, timeout=timeout, env=ENV)


def prompt_csv(path, count):
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["prompt", "seconds", "seed"])
        for i in range(count):
            writer.writerow([f"a person {ACTIONS[i % len(ACTIONS)]}", SECONDS[i % len(SECONDS)], i])
    return str(path)


def manifest(out):
    with open(os.path.join(out, "manifest.csv"), newline="") as f:
        return list(csv.DictReader(f))


def check_written(moddm_native, out, rows):
    """Every ok row's file is a whole motion of its duration; nothing half-written is left."""
    for row in rows:
        assert row["status"] == "ok", row
        path, frames = os.path.join(out, row["file"]), round(float(row["seconds"]) * 20)
        features = moddm_native.read_motion_features(path)
        if path.endswith(".bvh"):  # features are read from joint velocities: one row fewer than the frames
            assert f"Frames: {frames}\n" in open(path).read()
            frames -= 1
        assert features.shape == (frames, 263), row
        assert np.isfinite(features).all()
    assert not glob.glob(os.path.join(out, ".*.tmp"))


def test_local_cluster_writes_every_prompt_reports_failures_and_resumes(moddm_native, tmp_path):
    prompts = prompt_csv(tmp_path / "prompts.csv", 12)
    with open(prompts, "a") as f:
        f.write("a person waves,700,1\n"  # over the model's 600 s: the worker reports it
                "a person bows,soon,2\n")  # not a number: never sent
    out = str(tmp_path / "out")
    args = ["--prompts", prompts, "--out", out, "--workers", "2", "--steps", "25", "--chunk", "3"]
    first = batch(*args)
    assert first.returncode == 1, first.stdout + first.stderr
    assert "12 written (0 from before), 2 failed, 0 not run" in first.stdout
    assert "failed: line 14 'a person waves': " in first.stdout and "outside what one request supports" in first.stdout
    assert "failed: line 15 'a person bows': duration 'soon' or seed '2' is not a number" in first.stdout
    assert re.search(r"\[13/13\] .*ETA 0s", first.stdout)
    rows = manifest(out)
    assert [int(r["index"]) for r in rows] == list(range(1, 15))
    assert [r["status"] for r in rows] == ["ok"] * 12 + ["failed"] * 2
    assert rows[0] == dict(index="1", line="2", prompt="a person walks forward", seconds="2", seed="0",
                           file="001_a_person_walks_forward.bvh", status="ok", worker=rows[0]["worker"], error="")
    assert len({r["worker"] for r in rows[:12]}) == 2  # both workers generated
    check_written(moddm_native, out, rows[:12])
    assert sorted(os.listdir(out)) == sorted(["manifest.csv"] + [r["file"] for r in rows[:12]])

    # A re-run generates only what is missing: the deleted file and the failed prompts.
    os.remove(os.path.join(out, rows[4]["file"]))
    kept = {r["file"]: os.stat(os.path.join(out, r["file"])).st_mtime_ns for r in rows[:12] if r is not rows[4]}
    again = batch(*args)
    assert again.returncode == 1, again.stdout + again.stderr
    assert "11 of 14 prompts already written" in again.stdout and "2 prompts on 2 workers" in again.stdout
    assert "12 written (11 from before), 2 failed" in again.stdout
    assert kept == {f: os.stat(os.path.join(out, f)).st_mtime_ns for f in kept}
    check_written(moddm_native, out, manifest(out)[:12])


def _worker_address(log, deadline):
    while time.monotonic() < deadline:
        found = re.search(r"Start worker at:\s+(tcp://\S+)", log.read_text())
        if found:
            return found.group(1)
        time.sleep(0.2)
    raise AssertionError(f"no worker started: {log.read_text()[-2000:]}")


@pytest.fixture
def cluster(tmp_path):
    """A dask-scheduler and 2 dask-workers without nannies (a killed worker stays dead), as on several machines."""
    started = []

    def start(name, *command):
        log = tmp_path / f"{name}.log"
        started.append(subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=open(log, "w"), env=ENV,
                                        start_new_session=True))
        return started[-1], log

    scheduler_file = tmp_path / "scheduler.json"
    try:
        scheduler, _ = start("scheduler", "dask-scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(scheduler_file))
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        workers = [start(f"worker{i}", "dask-worker", address, "--no-nanny", "--nthreads", "1", "--no-dashboard")
                   for i in range(2)]
        yield address, {_worker_address(log, deadline): process for process, log in workers}, scheduler
    finally:
        for process in started:
            if process.poll() is None:
                process.terminate()
        for process in started:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def batch_with_a_kill(address, workers, count, out, log, results, kill):
    """Runs `count` prompts on the scheduler, calls kill(results per worker) once `results` have come, and returns
    (exit code, output) when the batch ends."""
    prompts = prompt_csv(os.path.join(os.path.dirname(out), "prompts.csv"), count)
    client = subprocess.Popen([sys.executable, SCRIPT, "--prompts", prompts, "--out", out, "--scheduler", address,
                               "--format", "npy", "--steps", "25", "--chunk", "2", "--timeout", "10"],
                              stdout=open(log, "w"), stderr=subprocess.STDOUT, text=True, env=ENV)
    try:
        deadline = time.monotonic() + 240
        while client.poll() is None and time.monotonic() < deadline:
            text = log.read_text()
            counts = {a: text.count(f"({a})") for a in workers}
            if sum(counts.values()) >= results:
                kill(counts)
                break
            time.sleep(0.1)
        else:
            raise AssertionError(f"fewer than {results} results: {log.read_text()}")
        client.wait(timeout=240)
    finally:
        if client.poll() is None:
            client.kill()
    return client.returncode, log.read_text()


def test_killed_worker_still_completes_every_prompt(moddm_native, cluster, tmp_path):
    address, workers, _ = cluster
    killed = []

    def kill_the_busier(counts):
        killed.append(max(counts, key=counts.get))
        os.kill(workers[killed[0]].pid, signal.SIGKILL)
        workers[killed[0]].wait()

    out = str(tmp_path / "out")
    code, text = batch_with_a_kill(address, workers, 20, out, tmp_path / "client.log", 4, kill_the_busier)
    assert code == 0, text
    [victim] = killed
    assert f"worker {victim} left (1 remain)" in text
    assert "20 written (0 from before), 0 failed, 0 not run" in text
    rows = manifest(out)
    assert [int(r["index"]) for r in rows] == list(range(1, 21))
    check_written(moddm_native, out, rows)
    [survivor] = set(workers) - {victim}
    by_worker = {a: sum(r["worker"] == a for r in rows) for a in workers}
    assert by_worker[victim] >= 1 and by_worker[survivor] >= 10 and sum(by_worker.values()) == 20
    # A worker's motion is the one its prompt and seed give anywhere (up to the float rounding of another LibTorch
    # thread count).
    row = next(r for r in rows if r["worker"] == survivor)
    direct = moddm_native.Generator(MODEL).generate(row["prompt"], seconds=float(row["seconds"]), seed=int(row["seed"]),
                                                    steps=25)[0]
    np.testing.assert_allclose(np.load(os.path.join(out, row["file"])), direct, atol=1e-5)


def test_lost_scheduler_stops_the_batch_and_keeps_what_was_written(cluster, tmp_path):
    address, workers, scheduler = cluster
    out = str(tmp_path / "out")
    code, text = batch_with_a_kill(address, workers, 40, out, tmp_path / "client.log", 2, lambda _: scheduler.kill())
    assert code == 2, text
    assert "the scheduler dropped the batch" in text and "Traceback" not in text
    rows = manifest(out)
    written = [r for r in rows if r["status"] == "ok"]
    assert len(rows) == 40 and 2 <= len(written) < 40
    assert {r["status"] for r in rows} == {"ok", "not run"}, [r for r in rows if r["status"] == "failed"]
    assert f"{len(written)} written (0 from before), 0 failed, {40 - len(written)} not run" in text
    assert sorted(os.listdir(out)) == sorted(["manifest.csv"] + [r["file"] for r in written])


def test_lengths_from_the_text(moddm_native, tmp_path):
    """--seconds auto with a model that reads sentences: each prompt as long as the training motions near it (the
    manifest keeps 'auto', and a resume finds the files by it)."""
    v4 = os.path.join(ROOT, "models", "v4")
    prompts = tmp_path / "prompts.csv"
    prompts.write_text("prompt,seconds,seed\na person jogs forward,,1\na woman waves at a friend,,2\n")
    out = str(tmp_path / "out")
    args = ["--prompts", str(prompts), "--out", out, "--model", v4, "--seconds", "auto", "--steps", "5"]
    result = batch(*args)
    assert result.returncode == 0, result.stdout + result.stderr
    rows = manifest(out)
    assert [r["seconds"] for r in rows] == ["auto", "auto"], rows
    generator = moddm_native.Generator(v4)
    for row in rows:
        [(_, seconds)] = generator.clauses(row["prompt"], "auto")
        assert f"Frames: {round(seconds * 20)}\n" in open(os.path.join(out, row["file"])).read(), (row, seconds)
    assert "2 from before" in batch(*args).stdout


def test_bad_input_fails_fast_with_a_message(tmp_path):
    prompts = prompt_csv(tmp_path / "prompts.csv", 2)
    out = str(tmp_path / "out")
    (tmp_path / "empty.txt").write_text("# only a comment\n\n")
    cases = [
        (["--prompts", str(tmp_path / "missing.txt")], "no prompt file at"),
        (["--prompts", str(tmp_path / "empty.txt")], "no prompts in"),
        (["--prompts", prompts, "--model", str(tmp_path / "no-model")], "no model directory at"),
        (["--prompts", prompts, "--scheduler", "localhost"], "bad scheduler address 'localhost'"),
        (["--prompts", prompts, "--scheduler", "tcp://127.0.0.1:9", "--timeout", "2"],
         "Timed out trying to connect to tcp://127.0.0.1:9 after 2 s"),
    ]
    for args, message in cases:
        begin = time.monotonic()
        result = batch(*args, "--out", out, timeout=60)
        assert result.returncode == 2 and message in result.stderr, (args, result.stdout, result.stderr)
        assert time.monotonic() - begin < 30, args
    assert not os.path.exists(out)  # nothing written when nothing could run
