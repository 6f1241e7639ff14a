#!/usr/bin/python3
"""Training throughput, data-parallel over Gloo (docs/DISTRIBUTED.md): samples/s of `moddm train vq` and
`moddm train diffusion` at the shipped models' sizes on synthetic clips, for 1 process with 1 and with 2 ATen
threads and for 2 processes of 1 thread each (launched as torchrun does: WORLD_SIZE, RANK, MASTER_ADDR,
MASTER_PORT). The global batch is the same in every row, so 2 processes each compute half of it.
samples/s = batch x steps / the training loop's seconds (the CSV logs; validation, start-up and data loading
excluded). Run: /usr/bin/python3 bench/distributed_training.py [--build build] [--batch 16] [--steps 20]"""
import argparse
import csv
import os
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def synthetic_set(root: Path, clips=48):
    """A prepared set in HumanML3D layout: clips of 64-124 frames with two captions each."""
    (root / "new_joint_vecs").mkdir(parents=True)
    (root / "texts").mkdir()
    rng = np.random.default_rng(0)
    ids = []
    for i in range(clips):
        frames = 64 + 4 * (i % 16)
        f = np.sin(np.arange(frames)[:, None] * 0.1 * (1 + i % 3)) + 0.05 * rng.standard_normal((frames, 263))
        np.save(root / "new_joint_vecs" / f"c{i}.npy", f.astype(np.float32))
        verb = ["walks", "runs", "waves"][i % 3]
        (root / "texts" / f"c{i}.txt").write_text(f"a person {verb} forward#a/DET#0.0#0.0\nsomeone {verb}#a/DET#0.0#0.0\n")
        ids.append(f"c{i}")
    (root / "train.txt").write_text("\n".join(ids[: clips - 8]) + "\n")
    (root / "val.txt").write_text("\n".join(ids[clips - 8:]) + "\n")
    np.save(root / "Mean.npy", np.zeros(263, np.float32))
    np.save(root / "Std.npy", np.ones(263, np.float32))


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(moddm, args, processes, threads):
    """Runs `moddm train ...args` as `processes` ranks; fails loudly with the first failing rank's output."""
    port = free_port()
    procs = []
    for rank in range(processes):
        env = dict(os.environ)
        if processes > 1:
            env.update(WORLD_SIZE=str(processes), RANK=str(rank), MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
        procs.append(subprocess.Popen([moddm, "train", *args, "--threads", str(threads), "--dist-timeout", "120"],
                                      env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
    for p in procs:
        out, _ = p.communicate()
        if p.returncode != 0:
            sys.exit(f"moddm train {' '.join(args)} failed:\n{out[-3000:]}")


def last_row(path):
    with open(path) as f:
        return list(csv.DictReader(f))[-1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", default=str(ROOT / "build"))
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--steps", type=int, default=20)
    a = ap.parse_args()
    moddm = str(Path(a.build) / "native" / "cli" / "moddm")
    print(f"{os.cpu_count()} CPU cores; global batch {a.batch}, {a.steps} steps per run, shipped model sizes")
    print(f"{'command':16} {'processes x threads':>20} {'samples/s':>10}")
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        synthetic_set(data)
        for processes, threads in [(1, 1), (1, 2), (2, 1)]:
            model = Path(tmp) / f"model_{processes}x{threads}"
            common = ["--data", str(data), "--model", str(model), "--batch", str(a.batch),
                      "--iterations", str(a.steps), "--log-every", str(a.steps), "--val-every", "0",
                      "--checkpoint-every", "0"]
            run(moddm, ["vq", *common, "--window", "64", "--val-clips", "2", "--search", "1"], processes, threads)
            seconds = float(last_row(model / "train_vq.csv")["seconds"])
            print(f"{'train vq':16} {f'{processes} x {threads}':>20} {a.batch * a.steps / seconds:>10.1f}")
            run(moddm, ["diffusion", *common, "--val-samples", "16"], processes, threads)
            ips = float(last_row(model / "train_diffusion.csv")["iterations_per_second"])
            print(f"{'train diffusion':16} {f'{processes} x {threads}':>20} {a.batch * ips:>10.1f}")


if __name__ == "__main__":
    main()
