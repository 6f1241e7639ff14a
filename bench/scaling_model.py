#!/usr/bin/env python3
"""A model, not a measurement: compute time against gradient all-reduce time per training step for the shipped
model sizes (models/default/*.json) data-parallel over N GPUs with NCCL's ring all-reduce.

Each GPU sends and receives 2(N-1)/N x the gradient bytes per step (fp32 gradients, 4 bytes per parameter).
Compute per step is 6 x (multiply-adds of one forward pass, counted per layer below) x the per-GPU share of
the global batch, at an assumed sustained throughput. Usage: bench/scaling_model.py [--gpus 8]
[--tflops 20] [--bandwidth-gbs 25 200] [--batch B]. docs/DISTRIBUTED.md shows its output with the defaults.
"""
import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def vq_counts(config, window):
    """Parameters and forward multiply-adds per clip of the VQ-VAE (mirrors VqVaeImpl in native/models/vqvae.cpp)."""
    w, h, i, r = config["width"], config["code_dim"], config["input_dim"], config["res_depth"]
    params, macs = 0, 0

    def conv(cin, cout, k, positions):
        nonlocal params, macs
        params += cin * cout * k + cout
        macs += cin * cout * k * positions

    t = window
    conv(i, w, 3, t)
    for _ in range(config["down_sampling"]):
        t //= 2
        conv(w, w, 4, t)
        for _ in range(r):
            conv(w, w, 3, t)
            conv(w, w, 1, t)
    conv(w, h, 3, t)
    conv(h, w, 3, t)
    for _ in range(config["down_sampling"]):
        for _ in range(r):
            conv(w, w, 3, t)
            conv(w, w, 1, t)
        t *= 2
        conv(w, w, 3, t)
    conv(w, w, 3, t)
    conv(w, i, 3, t)
    return params, macs


def diffusion_counts(manifest):
    """Parameters (as trained, from diffusion.json) and forward multiply-adds per caption: every weight once per
    token it applies to (49 motion tokens; the text encoder's words and null tokens), attention scores left out."""
    c = manifest["config"]
    params = manifest["training"]["parameters"]
    d, t = c["denoiser"], c["text_encoder"]
    text_tokens = t["max_words"] + t["null_tokens"]
    text_params = t["layers"] * 12 * t["width"] ** 2
    denoiser_params = params - text_params - t["vocab_size"] * t["width"]
    return params, denoiser_params * d["max_tokens"] + text_params * text_tokens


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gpus", type=int, default=8)
    ap.add_argument("--tflops", type=float, default=20.0, help="sustained TFLOP/s per GPU (assumed)")
    ap.add_argument("--bandwidth-gbs", type=float, nargs="+", default=[25.0, 200.0],
                    help="all-reduce bus bandwidth per GPU, GB/s (PCIe 4.0 x16 ~25, NVLink ~200)")
    ap.add_argument("--batch", type=int, default=0, help="global batch (default: the shipped models' own)")
    a = ap.parse_args()
    vq = json.loads((ROOT / "models/default/vqvae.json").read_text())
    diff = json.loads((ROOT / "models/default/diffusion.json").read_text())
    rows = []
    p, m = vq_counts(vq["config"], vq["training"]["window"])
    rows.append(("VQ-VAE", p, m, vq["training"]["batch"]))
    p, m = diffusion_counts(diff)
    rows.append(("diffusion", p, m, diff["training"]["batch"]))
    n = a.gpus
    print(f"MODEL (not a measurement): {n} GPUs, ring all-reduce 2(N-1)/N x bytes, fp32 gradients, "
          f"{a.tflops:g} TFLOP/s sustained per GPU")
    head = f"{'model':10} {'params':>10} {'grad MB':>8} {'batch':>5} {'compute ms':>10}"
    for bw in a.bandwidth_gbs:
        head += f" {'allreduce ms @' + format(bw, 'g') + 'GB/s':>22} {'comm share':>10}"
    print(head)
    for name, params, macs, batch in rows:
        batch = a.batch or batch
        grad_bytes = 4 * params
        compute_s = 6 * macs * (batch / n) / (a.tflops * 1e12)
        line = f"{name:10} {params:>10,} {grad_bytes / 1e6:>8.1f} {batch:>5} {compute_s * 1e3:>10.3f}"
        for bw in a.bandwidth_gbs:
            comm_s = 2 * (n - 1) / n * grad_bytes / (bw * 1e9)
            line += f" {comm_s * 1e3:>22.3f} {comm_s / (comm_s + compute_s):>10.0%}"
        print(line)


if __name__ == "__main__":
    main()
