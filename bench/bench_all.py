"""One table of the project's performance figures, the native code against its eager PyTorch twin (bench/twin.py)
where both exist: the denoiser step, whole 8-s generations (T = 100 and 25, guidance on and off, 1, 4 and 8
variations), VQ-VAE decode, features -> joints, keying in Blender, diffusion training throughput and peak memory.
Times are medians of --runs runs; native and twin runs alternate so that load from other jobs hits both alike.

  /usr/bin/python3 bench/bench_all.py [--model models/default] [--build build] [--data ~/data/bandai]
        [--runs 3] [--threads 1] [--train-iterations 20] [--counts 1 4 8] [--sections ...] [--moddm CLI] [--profile]

Native and twin generation run in this one process on the same libtorch_cpu (Debian's LibTorch and python3-torch),
so one thread setting holds for both. The twin's generation is its sampling plus the native VQ-VAE decode, the
same work as Generator.generate(). Training: `moddm train diffusion --init-from MODEL` on a subset of --data
linked into a temporary directory (nothing is written next to the data), then the twin with the same loss,
AdamW and batch on the tokens that run cached."""
import argparse
import os
import random
import re
import shutil
import statistics
import subprocess
import sys
import tempfile

import numpy as np

BENCH = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(BENCH)
sys.path.insert(0, BENCH)
sys.path.insert(0, os.path.join(ROOT, "addon", "moddm"))
import torch  # noqa: E402
import _moddm  # noqa: E402
import twin  # noqa: E402
from timing import median_of, timings  # noqa: E402

PROMPT = "a person walks forward"
SECTIONS = ["denoiser", "generation", "decode", "processes", "keying", "training"]
SECONDS = 8.0
BATCH = 64


class Table:
    def __init__(self):
        self.rows = []

    def failed(self, section, error):
        self.rows.append((f"{section}: failed ({str(error).strip().splitlines()[-1][:80]})", None, None, "s", None))
        print(f"  {section} failed: {error}", file=sys.stderr, flush=True)

    def add(self, item, native, twin_value=None, unit="s", faster_is="lower"):
        """faster_is: 'lower' for times, 'higher' for rates; the last column is the native speed-up either way."""
        speedup = None
        if native is not None and twin_value is not None:
            speedup = twin_value / native if faster_is == "lower" else native / twin_value
        self.rows.append((item, native, twin_value, unit, speedup))
        print(f"  {item}: native {_fmt(native, unit)}, twin {_fmt(twin_value, unit)}", file=sys.stderr, flush=True)

    def print(self):
        w = max(len(r[0]) for r in self.rows)
        print(f"| {'item'.ljust(w)} | {'native':>12} | {'twin':>12} | native speed-up |")
        print(f"|{'-' * (w + 2)}|{'-' * 14}:|{'-' * 14}:|----------------:|")
        for item, native, twin_value, unit, speedup in self.rows:
            s = f"{speedup:.2f}x" if speedup is not None else ""
            print(f"| {item.ljust(w)} | {_fmt(native, unit):>12} | {_fmt(twin_value, unit):>12} | {s:>15} |")


def _fmt(value, unit):
    if value is None:
        return "-"
    if unit == "s":
        return f"{value * 1000:.1f} ms" if value < 1 else f"{value:.3f} s"
    return f"{value:.1f} {unit}"


def alternate(runs, native, twin_work):
    """Medians of native() and twin_work() timed in turn."""
    a, b = [], []
    for _ in range(runs):
        a += timings(1, native)
        b += timings(1, twin_work)
    return statistics.median(a), statistics.median(b)


# Runs argv[2:] and writes its wall time and peak RSS (kB) to argv[1]. A fork of this small interpreter, not of the
# benchmark: a forked child's high-water mark starts at its parent's resident size (Linux keeps it across exec).
_MEASURE = """import os, sys, time
start = time.perf_counter()
pid = os.fork()
if pid == 0:
    os.execv(sys.argv[2], sys.argv[2:])
_, status, usage = os.wait4(pid, 0)
with open(sys.argv[1], "w") as f:
    f.write(f"{time.perf_counter() - start} {usage.ru_maxrss} {os.waitstatus_to_exitcode(status)}")
"""


def run_measured(cmd):
    """Runs cmd; its wall time, peak RSS (MB) and stdout."""
    with tempfile.TemporaryDirectory() as tmp:
        report = os.path.join(tmp, "report")
        p = subprocess.run([sys.executable, "-c", _MEASURE, report, *cmd], capture_output=True, text=True)
        with open(report) as f:
            wall, peak_kb, code = f.read().split()
    if int(code) != 0 or p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{p.stderr[-2000:]}")
    return float(wall), int(peak_kb) / 1024, p.stdout


def peak_and_wall(cmd, runs):
    walls, peaks = [], []
    for _ in range(runs):
        wall, peak, _ = run_measured(cmd)
        walls.append(wall)
        peaks.append(peak)
    return statistics.median(walls), max(peaks)


def bench_denoiser(table, model, generator, build, model_dir, threads):
    """The forward pass of one guided step: caption and null rows over 40 tokens."""
    out = subprocess.run([os.path.join(build, "bench", "bench_generate"), model_dir, "--threads", str(threads)],
                         check=True, capture_output=True, text=True).stdout
    m = re.search(r"denoiser forward, .*: ([\d.]+) ms", out)
    chained = re.search(r"30 s, 5 clauses, (\d+) windows.*: ([\d.]+) s", out)
    L = twin.tokens_for_seconds(model.config, SECONDS)
    with torch.no_grad():
        text = model.condition([generator.encode_prompt(PROMPT), []])
        x = torch.randint(0, model.config["denoiser"]["num_codes"], (2, L))
        t = torch.full((2,), model.config["denoiser"]["steps"] // 2, dtype=torch.long)
        valid = torch.ones(2, L, dtype=torch.bool)
        twin_s = median_of(31, lambda: model(x, t, valid, text))
    table.add(f"denoiser forward, one guided step (2 x {L} tokens)", float(m.group(1)) / 1000 if m else None, twin_s)
    if chained:
        table.add(f"generate 30 s, 5 clauses, {chained.group(1)} windows (bench_generate, one run)",
                  float(chained.group(2)))


def bench_generation(table, model, schedule, generator, vqvae, runs, counts):
    ids = generator.encode_prompt(PROMPT)
    L = twin.tokens_for_seconds(model.config, SECONDS)
    guided = generator.info["sampling"]["guidance"]
    truncation = generator.info["sampling"]["truncation"]
    T = model.config["denoiser"]["steps"]
    per_step = {}
    generator.generate(PROMPT, seconds=SECONDS, steps=5)  # first-call allocations out of the timings
    twin.generate_tokens(model, schedule, ids, L, steps=5, guidance=guided)
    for steps in (T, 25):
        for guidance in (guided, 1.0):
            for count in counts:
                def native():
                    generator.generate(PROMPT, seconds=SECONDS, steps=steps, guidance=guidance, count=count)

                def twin_work():
                    tokens = twin.generate_tokens(model, schedule, ids, L, count, steps, guidance, truncation)
                    for row in tokens.numpy():
                        vqvae.decode(row)

                n, w = alternate(runs, native, twin_work)
                per_step[(steps, guidance, count)] = (n, w)
                g = f"guidance {guidance:g}" if guidance != 1.0 else "no guidance"
                table.add(f"generate {SECONDS:g} s, T = {steps}, {g}, count {count}", n, w)
    for guidance in (guided, 1.0):
        if (T, guidance, 1) in per_step and (25, guidance, 1) in per_step:
            (n100, w100), (n25, w25) = per_step[(T, guidance, 1)], per_step[(25, guidance, 1)]
            g = "guided" if guidance != 1.0 else "unguided"
            table.add(f"sampler step, {g} ((T={T} - T=25) / {T - 25})", (n100 - n25) / (T - 25),
                      (w100 - w25) / (T - 25))


def bench_processes(table, moddm, model_dir, ids, runs):
    """Whole processes, for end-to-end time and peak memory (RSS high-water mark)."""
    with tempfile.TemporaryDirectory() as tmp:
        native_cmd = [moddm, "generate", PROMPT, "--seconds", str(SECONDS), "--model", model_dir,
                      "--out", os.path.join(tmp, "out.npy")]
        native_wall, native_peak = peak_and_wall(native_cmd, runs)
    twin_cmd = [sys.executable, os.path.join(BENCH, "twin.py"), "--model", model_dir, "--seconds", str(SECONDS),
                "--ids", *map(str, ids)]
    twin_wall, twin_peak = peak_and_wall(twin_cmd, runs)
    startup, _ = peak_and_wall([moddm, "--help"], runs)
    table.add("process end to end: `moddm generate` 8 s, T = 100, guided (twin: tokens only)", native_wall, twin_wall)
    table.add("process start-up alone (`moddm --help`)", startup)
    table.add("peak memory (RSS) of that process", native_peak, twin_peak, unit="MB", faster_is="higher")


def bench_decode(table, generator, vqvae, runs):
    tokens = np.asarray(generator.last_tokens[0]) if generator.last_tokens is not None else np.zeros(40, np.int64)
    table.add(f"VQ-VAE decode, {len(tokens)} tokens -> {4 * len(tokens)} frames",
              median_of(max(runs, 11), lambda: vqvae.decode(tokens)))
    features = vqvae.decode(tokens)
    table.add(f"features -> joints, {len(features)} frames",
              median_of(max(runs, 11), lambda: _moddm.features_to_joints(features)))


def bench_keying(table):
    blender = shutil.which("blender")
    if not blender:
        raise OSError("no blender on PATH")
    out = subprocess.run([blender, "-b", "--factory-startup", "--python-exit-code", "1", "-P",
                          os.path.join(BENCH, "bench_keying.py")], capture_output=True, text=True, check=True).stdout
    m = re.search(r"= keying total:\s+([\d.]+) ms", out)
    if m:
        table.add("keying 196 frames in Blender (solve + F-curves, best of 5)", float(m.group(1)) / 1000)


def subset(data_dir, clips, into):
    """A prepared dataset of every n-th training clip of data_dir, as links under `into`."""
    ids = _moddm.read_split_ids(data_dir, "train")
    ids = ids[::max(1, len(ids) // clips)][:clips]
    for name in ("new_joint_vecs", "texts"):
        os.makedirs(os.path.join(into, name))
    for name in ("Mean.npy", "Std.npy"):
        os.symlink(os.path.join(data_dir, name), os.path.join(into, name))
    for i in ids:
        os.symlink(os.path.join(data_dir, "new_joint_vecs", i + ".npy"), os.path.join(into, "new_joint_vecs", i + ".npy"))
        os.symlink(os.path.join(data_dir, "texts", i + ".txt"), os.path.join(into, "texts", i + ".txt"))
    with open(os.path.join(into, "train.txt"), "w") as f:
        f.write("\n".join(ids) + "\n")
    return ids


def twin_segments(generator, data, token_cache):
    """(tokens, word ids) per caption as make_segments of train_diffusion.cpp (at least 4 tokens)."""
    import json
    with open(token_cache) as f:
        clips = json.load(f)["clips"]
    train = _moddm.Dataset(data, "train")
    captions = {clip: train.captions(i) for i, clip in enumerate(train.ids)}
    out = []
    for clip in clips:
        tokens = clip["tokens"]
        for caption in captions[clip["id"]]:
            start, end = caption["start"], caption["end"]
            part = tokens if start == 0 and end == 0 else tokens[round(start * 5):round(end * 5)]
            ids = generator.encode_prompt(caption["text"])
            if len(part) >= 4 and ids:
                out.append((part, ids))
    return out


def twin_train(model_dir, generator, segments, iterations, seed=1234):
    """The twin's training steps: seconds per iteration, first one left out."""
    model = twin.load(model_dir).train()
    c = model.config
    schedule = twin.Schedule(c["denoiser"]["num_codes"], c["denoiser"]["steps"])
    K, T, max_tokens = schedule.K, schedule.T, c["denoiser"]["max_tokens"]
    optimizer = torch.optim.AdamW(model.parameters(), lr=4e-4, betas=(0.9, 0.96), weight_decay=0.01)
    gen = torch.Generator().manual_seed(seed)
    rng = random.Random(seed)

    def step():
        rows = [segments[rng.randrange(len(segments))] for _ in range(BATCH)]
        drop = [rng.random() < c["caption_drop"] for _ in range(BATCH)]
        L = min(max_tokens, max(len(r[0]) for r in rows))
        tokens = torch.full((BATCH, L), K, dtype=torch.long)
        valid = torch.zeros(BATCH, L, dtype=torch.bool)
        for b, (seq, _) in enumerate(rows):
            n = min(len(seq), max_tokens)
            begin = rng.randrange(len(seq) - n + 1)
            tokens[b, :n] = torch.tensor(seq[begin:begin + n])
            valid[b, :n] = True
        t = torch.randint(1, T + 1, (BATCH,), generator=gen)
        p_t = torch.full((BATCH,), 1.0 / T)
        x0 = tokens.clamp_max(K - 1)
        with torch.no_grad():
            x_t = schedule.q_sample(x0, t, gen)
        logits = model(x_t, t, valid, model.condition([r[1] for r in rows], drop))
        loss, _, _ = twin.diffusion_loss(schedule, x0, x_t, t, logits, valid, p_t, c["aux_weight"])
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        loss.item()

    return timings(iterations + 1, step)[1:]


def bench_training(table, moddm, model_dir, data_dir, generator, iterations, threads):
    log_every = max(1, iterations // 4)
    with tempfile.TemporaryDirectory() as tmp:
        data, run = os.path.join(tmp, "data"), os.path.join(tmp, "model")
        subset(data_dir, 256, data)
        os.makedirs(run)
        for name in ("vqvae.json", "vqvae.pt"):
            os.symlink(os.path.abspath(os.path.join(model_dir, name)), os.path.join(run, name))
        _, peak, _ = run_measured([moddm, "train", "diffusion", "--data", data, "--model", run, "--init-from", model_dir,
                                   "--iterations", str(iterations), "--batch", str(BATCH), "--threads", str(threads),
                                   "--log-every", str(log_every), "--checkpoint-every", "0"])
        with open(os.path.join(run, "train_diffusion.csv")) as f:
            rows = [line.strip().split(",") for line in f][1:]
        # The first window holds the first iterations' allocations.
        rates = [float(r[-1]) * BATCH for r in rows[1:]] or [float(r[-1]) * BATCH for r in rows]
        native_rate = statistics.median(rates)
        segments = twin_segments(generator, data, os.path.join(run, "tokens_train.json"))
    twin.configure_threads(threads)  # as the native run's --threads
    twin_rate = BATCH / statistics.median(twin_train(model_dir, generator, segments, iterations))
    table.add(f"diffusion training, batch {BATCH}, AdamW (samples/s)", native_rate, twin_rate, unit="/s",
              faster_is="higher")
    table.add("peak memory (RSS) of native training", peak, unit="MB")


def profile_twin(model, schedule, ids, steps, guidance):
    from torch.profiler import ProfilerActivity, profile
    L = twin.tokens_for_seconds(model.config, SECONDS)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        twin.generate_tokens(model, schedule, ids, L, steps=steps, guidance=guidance)
    print(f"\nTwin profile, {SECONDS:g} s, T = {steps}, guidance {guidance:g} (self CPU time):")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=os.path.join(ROOT, "models", "default"))
    p.add_argument("--build", default=os.path.join(ROOT, "build"))
    p.add_argument("--data", default=os.path.expanduser("~/data/bandai"), help="prepared dataset (read only)")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--threads", type=int, default=0, help="generation's cores, as `moddm generate --threads` (0: all)")
    p.add_argument("--train-threads", type=int, default=1, help="as `moddm train diffusion --threads`")
    p.add_argument("--counts", type=int, nargs="+", default=[1, 4, 8])
    p.add_argument("--train-iterations", type=int, default=20)
    p.add_argument("--sections", nargs="+", choices=SECTIONS, default=SECTIONS)
    p.add_argument("--moddm", help="the CLI for whole processes and training (default: BUILD/native/cli/moddm)")
    p.add_argument("--profile", action="store_true", help="also print the twin's op profile of one generation")
    a = p.parse_args()
    moddm = a.moddm or os.path.join(a.build, "native", "cli", "moddm")

    cores = twin.configure_generation_threads(a.threads)
    generator = _moddm.Generator(a.model, threads=cores)
    vqvae = _moddm.VqVae(a.model)
    model = twin.load(a.model)
    c = model.config
    schedule = twin.Schedule(c["denoiser"]["num_codes"], c["denoiser"]["steps"])
    ids = generator.encode_prompt(PROMPT)
    table = Table()
    work = {
        "denoiser": lambda: bench_denoiser(table, model, generator, a.build, a.model, cores),
        "generation": lambda: bench_generation(table, model, schedule, generator, vqvae, a.runs, a.counts),
        "decode": lambda: bench_decode(table, generator, vqvae, a.runs),
        "processes": lambda: bench_processes(table, moddm, a.model, ids, a.runs),
        "keying": lambda: bench_keying(table),
        "training": lambda: bench_training(table, moddm, a.model, a.data, generator, a.train_iterations, a.train_threads),
    }
    for section in a.sections:
        try:  # one section failing (a CLI mid-change, no Blender) leaves the rest of the table
            twin.configure_generation_threads(cores)  # training's thread setting ends with its section
            work[section]()
        except (RuntimeError, subprocess.CalledProcessError, OSError) as e:
            table.failed(section, getattr(e, "stderr", None) or e)
    print(f"\n{os.cpu_count()} cores; generation: 1 ATen thread, {cores} BLAS thread(s); training: "
          f"--threads {a.train_threads}; medians of {a.runs} runs\n")
    table.print()
    if a.profile:
        profile_twin(model, schedule, ids, c["denoiser"]["steps"], c["sampling"]["guidance"])


if __name__ == "__main__":
    main()
