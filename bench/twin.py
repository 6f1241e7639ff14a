"""An eager PyTorch twin of the native diffusion model: the text encoder, the denoiser, the mask-and-replace
schedule, the sampler and the training loss of native/models/, op for op in the same order, so that with the
same weights and seed it samples the same tokens (LibTorch and Python torch share the CPU mt19937 generator and,
with Debian's packages, the same libtorch_cpu). Word ids come from the native module (Generator.encode_prompt).

Use Debian's torch: /usr/bin/python3 (the PATH python3 lacks numpy)."""
import ctypes
import json
import math
import os

import torch
from torch import nn

LOG_ZERO = -70.0  # kLogZero of diffusion_schedule.h


def _set_openblas_threads(threads):
    try:
        ctypes.CDLL("libblas.so.3").openblas_set_num_threads(threads)
    except (OSError, AttributeError):
        pass  # not OpenBLAS: nothing to set


def configure_threads(threads):
    """configure_torch_threads of torch_runtime.cpp (training): ATen threads, and OpenBLAS single-threaded inside
    several ATen threads (2 BLAS threads beside one)."""
    torch.set_num_threads(threads)
    _set_openblas_threads(1 if threads > 1 else 2)


def configure_generation_threads(cores):
    """configure_generation_threads of torch_runtime.cpp: one ATen thread, `cores` BLAS threads (0: every core)."""
    cores = cores if cores > 0 else (os.cpu_count() or 1)
    torch.set_num_threads(1)
    _set_openblas_threads(cores)
    return cores


# ---------------------------------------------------------------------------------------------------------------
# Network (text_encoder.cpp, denoiser.cpp); module names match the native ones so diffusion.pt loads by name.

class Attention(nn.Module):
    def __init__(self, width, heads, context_width, dropout):
        super().__init__()
        self.heads = heads
        self.query = nn.Linear(width, width)
        self.key = nn.Linear(context_width, width)
        self.value = nn.Linear(context_width, width)
        self.out = nn.Linear(width, width)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x, context, context_valid):
        B, L, D = x.shape
        S = context.shape[1]
        dh = D // self.heads
        q = self.query(x).view(B, L, self.heads, dh).transpose(1, 2)
        k = self.key(context).view(B, S, self.heads, dh).transpose(1, 2)
        v = self.value(context).view(B, S, self.heads, dh).transpose(1, 2)
        scores = torch.matmul(q, k.transpose(-2, -1)) / math.sqrt(dh)
        scores = scores.masked_fill(~context_valid.view(B, 1, 1, S), -1e9)
        att = self.dropout(torch.softmax(scores, -1))
        return self.out(torch.matmul(att, v).transpose(1, 2).reshape(B, L, D))


def feed_forward(width, dropout):
    return nn.Sequential(nn.Linear(width, 4 * width), nn.GELU(), nn.Linear(4 * width, width), nn.Dropout(dropout))


class TextEncoder(nn.Module):
    def __init__(self, c):
        super().__init__()
        D = c["width"]
        self.max_words, self.null_tokens = c["max_words"], c["null_tokens"]
        self.words = nn.Embedding(c["vocab_size"], D)
        self.positions = nn.Embedding(c["max_words"], D)
        self.layers = c["layers"]
        for i in range(self.layers):
            self.add_module(f"norm1_{i}", nn.LayerNorm(D))
            self.add_module(f"attention{i}", Attention(D, c["heads"], D, c["dropout"]))
            self.add_module(f"norm2_{i}", nn.LayerNorm(D))
            self.add_module(f"mlp{i}", feed_forward(D, c["dropout"]))
        self.final_norm = nn.LayerNorm(D)
        self.null_condition = nn.Parameter(torch.zeros(c["null_tokens"], D))

    def forward(self, ids, valid):
        x = self.words(ids) + self.positions(torch.arange(ids.shape[1])).unsqueeze(0)
        for i in range(self.layers):
            h = getattr(self, f"norm1_{i}")(x)
            x = x + getattr(self, f"attention{i}")(h, h, valid)
            x = x + getattr(self, f"mlp{i}")(getattr(self, f"norm2_{i}")(x))
        return self.final_norm(x), valid

    def null(self, batch):
        return (self.null_condition.unsqueeze(0).expand(batch, -1, -1),
                torch.ones(batch, self.null_tokens, dtype=torch.bool))


class AdaLayerNorm(nn.Module):
    def __init__(self, width, steps):
        super().__init__()
        self.step = nn.Embedding(steps + 1, width)
        self.modulation = nn.Linear(width, 2 * width)
        self.norm = nn.LayerNorm(width, elementwise_affine=False)

    def forward(self, x, t):
        scale, shift = self.modulation(torch.nn.functional.silu(self.step(t))).unsqueeze(1).chunk(2, -1)
        return self.norm(x) * (1 + scale) + shift


class DenoiserBlock(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.norm_self = AdaLayerNorm(c["width"], c["steps"])
        self.self_attention = Attention(c["width"], c["heads"], c["width"], c["dropout"])
        self.norm_cross = AdaLayerNorm(c["width"], c["steps"])
        self.cross_attention = Attention(c["width"], c["heads"], c["context_width"], c["dropout"])
        self.norm_mlp = nn.LayerNorm(c["width"])
        self.mlp = feed_forward(c["width"], c["dropout"])

    def forward(self, x, t, valid, text):
        h = self.norm_self(x, t)
        x = x + self.self_attention(h, h, valid)
        x = x + self.cross_attention(self.norm_cross(x, t), text[0], text[1])
        return x + self.mlp(self.norm_mlp(x))


class Denoiser(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.tokens = nn.Embedding(c["num_codes"] + 1, c["width"])
        self.positions = nn.Embedding(c["max_tokens"], c["width"])
        self.layers = c["layers"]
        for i in range(self.layers):
            self.add_module(f"block{i}", DenoiserBlock(c))
        self.final_norm = nn.LayerNorm(c["width"])
        self.head = nn.Linear(c["width"], c["num_codes"])

    def forward(self, x_t, t, valid, text):
        x = self.tokens(x_t) + self.positions(torch.arange(x_t.shape[1])).unsqueeze(0)
        for i in range(self.layers):
            x = getattr(self, f"block{i}")(x, t, valid, text)
        return self.head(self.final_norm(x))


def _pad(condition, length):
    features, valid = condition
    extra = length - features.shape[1]
    if extra == 0:
        return condition
    return (torch.cat([features, features.new_zeros(features.shape[0], extra, features.shape[2])], 1),
            torch.cat([valid, valid.new_zeros(valid.shape[0], extra)], 1))


class MotionDiffusion(nn.Module):
    def __init__(self, config):
        super().__init__()
        self.config = config
        self.text_encoder = TextEncoder(config["text_encoder"])
        self.denoiser = Denoiser(config["denoiser"])

    def condition(self, ids, drop=None):
        """MotionDiffusionImpl::condition: word-id lists -> (features, valid); an empty list or drop[b] gives the
        null condition."""
        B = len(ids)
        S = max([1] + [min(len(w), self.text_encoder.max_words) for w in ids])
        packed = torch.zeros(B, S, dtype=torch.long)
        valid = torch.zeros(B, S, dtype=torch.bool)
        for b, w in enumerate(ids):
            n = min(len(w), S)
            packed[b, :n] = torch.tensor(w[:n], dtype=torch.long)
            valid[b, :n] = True
        use_null = torch.tensor([len(w) == 0 or (drop is not None and drop[b]) for b, w in enumerate(ids)])
        null = self.text_encoder.null(B)
        if bool(use_null.all()):
            return null
        valid = valid.clone()
        valid[:, 0] = True  # rows without words attend to one pad word, then take the null condition
        text = self.text_encoder(packed, valid)
        s = max(text[0].shape[1], null[0].shape[1])
        (fa, va), (fb, vb) = _pad(text, s), _pad(null, s)
        return torch.where(use_null.view(-1, 1, 1), fb, fa), torch.where(use_null.view(-1, 1), vb, va)

    def forward(self, x_t, t, valid, text):
        return self.denoiser(x_t, t, valid, text)


def load(model_dir):
    """The twin with diffusion.pt's weights (stored float16, converted to float32 as the native loader does)."""
    with open(os.path.join(model_dir, "diffusion.json")) as f:
        manifest = json.load(f)
    model = MotionDiffusion(manifest["config"])
    archive = torch.jit.load(os.path.join(model_dir, manifest.get("weights", "diffusion.pt")))
    stored = {name: t.float() for name, t in list(archive.named_parameters()) + list(archive.named_buffers())}
    model.load_state_dict(stored, strict=True)
    return model.eval()


# ---------------------------------------------------------------------------------------------------------------
# Schedule (diffusion_schedule.cpp).

def _clamped_log(p):
    return max(math.log(p), LOG_ZERO) if p > 0 else LOG_ZERO


class Schedule:
    def __init__(self, num_codes, steps=100, alpha_bar_1=0.99999, alpha_bar_T=0.000009, gamma_bar_1=0.000009,
                 gamma_bar_T=0.99999):
        self.K, self.T = num_codes, steps
        ab = [1.0] + [alpha_bar_1 + (t - 1) / (steps - 1) * (alpha_bar_T - alpha_bar_1) for t in range(1, steps + 1)]
        gb = [0.0] + [gamma_bar_1 + (t - 1) / (steps - 1) * (gamma_bar_T - gamma_bar_1) for t in range(1, steps + 1)]
        tables = [[[LOG_ZERO] * (steps + 1) for _ in range(steps + 1)] for _ in range(4)]
        for s in range(steps + 1):
            for t in range(s, steps + 1):
                alpha = ab[t] / ab[s]
                keep = (1.0 - gb[t]) / (1.0 - gb[s])
                beta = max(keep - alpha, 0.0) / num_codes
                for table, p in zip(tables, (alpha, beta, 1.0 - keep, keep)):
                    table[s][t] = _clamped_log(p)
        self.log_alpha, self.log_beta, self.log_gamma, self.log_1m_gamma = (
            torch.tensor(t, dtype=torch.float64).to(torch.float32) for t in tables)

    def transition(self, s, t):
        return tuple(table[s, t].view(-1, 1, 1)
                     for table in (self.log_alpha, self.log_beta, self.log_gamma, self.log_1m_gamma))

    def push(self, log_x_s, s, t):
        log_alpha, log_beta, log_gamma, _ = self.transition(s, t)
        codes = log_x_s.narrow(2, 0, self.K)
        mask = log_x_s.narrow(2, self.K, 1)
        code_mass = torch.logsumexp(codes, 2, True)
        to_codes = torch.logaddexp(codes + log_alpha, code_mass + log_beta)
        to_mask = torch.logaddexp(mask, code_mass + log_gamma)
        return torch.cat([to_codes, to_mask], 2).clamp(LOG_ZERO, 0.0)

    def posterior(self, log_x0, x_t, s, t):
        """log p(k_s | k_t) from the x0 prediction, as MaskAndReplaceSchedule::posterior."""
        B, L = x_t.shape
        K = self.K
        is_mask = (x_t == K).unsqueeze(2)
        same = torch.nn.functional.one_hot(x_t.clamp_max(K - 1), K).to(torch.bool) & ~is_mask
        a0, b0, g0, _ = self.transition(torch.zeros_like(t), t)
        stay0 = torch.logaddexp(a0, b0)
        log_qt = torch.where(same, stay0.expand(B, L, K), torch.where(is_mask, g0, b0).expand(B, L, K))
        q = log_x0.clamp_min(LOG_ZERO) - log_qt
        q = q - torch.logsumexp(q, 2, True)
        zero = torch.full((B, L, 1), LOG_ZERO, dtype=q.dtype)
        pushed = self.push(torch.cat([q, zero], 2), torch.zeros_like(s), s)
        a, b, g, _ = self.transition(s, t)
        stay = torch.logaddexp(a, b)
        to_codes = torch.where(same, stay.expand(B, L, K), torch.where(is_mask, g, b).expand(B, L, K))
        from_mask = torch.where(is_mask, torch.zeros_like(zero), zero)
        out = pushed + torch.cat([to_codes, from_mask], 2)
        return (out - torch.logsumexp(out, 2, True)).clamp(LOG_ZERO, 0.0)

    def log_one_hot(self, tokens):
        oh = torch.nn.functional.one_hot(tokens.long(), self.K + 1).to(torch.float32)
        return (1.0 - oh) * LOG_ZERO

    def q_sample(self, x0, t, gen):
        return sample_categorical(self.push(self.log_one_hot(x0), torch.zeros_like(t), t), gen)


def sample_categorical(log_probs, gen):
    """Gumbel-max, as sample_categorical of diffusion_schedule.cpp (same draws from the same generator)."""
    u = torch.rand(log_probs.shape, generator=gen, dtype=log_probs.dtype)
    gumbel = -torch.log(-torch.log(u + 1e-30) + 1e-30)
    return (log_probs + gumbel).argmax(-1)


# ---------------------------------------------------------------------------------------------------------------
# Sampler (diffusion_sampler.cpp) and generation (MotionGenerator::generate for one window, no given tokens).

def guide(log_p_cond, log_p_uncond, scale):
    out = log_p_uncond + scale * (log_p_cond - log_p_uncond)
    return (out - torch.logsumexp(out, -1, True)).clamp(LOG_ZERO, 0.0)


def truncate(log_probs, r):
    if r >= 1.0:
        return log_probs
    values, order = log_probs.sort(-1, descending=True)
    p = values.exp()
    before = p.cumsum(-1) - p
    keep = torch.zeros_like(log_probs, dtype=torch.bool).scatter(-1, order, before < r)
    out = torch.where(keep, log_probs, torch.full_like(log_probs, LOG_ZERO))
    return (out - torch.logsumexp(out, -1, True)).clamp(LOG_ZERO, 0.0)


def sampling_steps(schedule_steps, steps):
    steps = steps or schedule_steps
    return [(k * schedule_steps + steps - 1) // steps for k in range(steps, 0, -1)]


def sample_tokens(schedule, predict, count, length, steps=0, guidance=4.0, truncation=1.0, seed=0):
    """predict(x_t, t, with_null) -> logits; returns [count, length] codes."""
    gen = torch.Generator().manual_seed(seed)
    ts = sampling_steps(schedule.T, steps)
    guided = guidance != 1.0
    x = torch.full((count, length), schedule.K, dtype=torch.long)
    for i, t in enumerate(ts):
        s = ts[i + 1] if i + 1 < len(ts) else 0
        if guided:
            both = torch.log_softmax(predict(torch.cat([x, x], 0), t, True), -1)
            log_x0 = guide(both.narrow(0, 0, count), both.narrow(0, count, count), guidance)
        else:
            log_x0 = torch.log_softmax(predict(x, t, False), -1).clamp_min(LOG_ZERO)
        log_x0 = truncate(log_x0, truncation)
        if s == 0:
            x = sample_categorical(log_x0, gen)  # the posterior at s = 0 is the x0 prediction itself
        else:
            x = sample_categorical(schedule.posterior(log_x0, x, torch.full((count,), s, dtype=torch.long),
                                                      torch.full((count,), t, dtype=torch.long)), gen)
    return x


def tokens_for_seconds(config, seconds):
    return max(1, round(seconds * config["fps"] / config["frames_per_token"]))


@torch.no_grad()
def generate_tokens(model, schedule, word_ids, length, count=1, steps=0, guidance=4.0, truncation=1.0, seed=0):
    """One window of `length` tokens for one caption's word ids ([] = unconditional): [count, length] codes."""
    both = model.condition([word_ids] * count + [[]] * count)
    cond = (both[0].narrow(0, 0, count), both[1].narrow(0, 0, count))
    valid = torch.ones(2 * count, length, dtype=torch.bool)

    def predict(x_t, t, with_null):
        rows = x_t.shape[0]
        return model(x_t, torch.full((rows,), t, dtype=torch.long), valid.narrow(0, 0, rows), both if with_null else cond)

    if not word_ids:
        guidance = 1.0  # the caption rows already hold the null condition
    return sample_tokens(schedule, predict, count, length, steps, guidance, truncation, seed)


# ---------------------------------------------------------------------------------------------------------------
# Training objective (diffusion_loss.cpp), for the training-throughput comparison.

def diffusion_loss(schedule, x0, x_t, t, logits, valid, p_t, aux_weight):
    K = schedule.K
    log_x0_pred = torch.log_softmax(logits, -1).clamp_min(LOG_ZERO)
    log_x0_true = schedule.log_one_hot(x0).narrow(2, 0, K)
    s = t - 1
    log_true = schedule.posterior(log_x0_true, x_t, s, t)
    log_model = schedule.posterior(log_x0_pred, x_t, s, t)
    kl = (log_true.exp() * (log_true - log_model)).sum(-1)
    idx = x0.long().unsqueeze(2)
    nll = -log_model.gather(2, idx).squeeze(2)  # at t = 1 the posterior is p̂(k_0)
    vb_tok = torch.where((t == 1).unsqueeze(1), nll, kl)
    aux_tok = -log_x0_pred.gather(2, idx).squeeze(2)
    v = valid.to(torch.float32)
    n = v.sum(1).clamp_min(1.0)
    vb = (vb_tok * v).sum(1) / n
    aux = (aux_tok * v).sum(1) / n
    w_aux = aux_weight * (2.0 - t.to(torch.float32) / schedule.T)
    w = 1.0 / (schedule.T * p_t.to(torch.float32))
    return ((vb + w_aux * aux) * w * n).sum() / n.sum(), vb, aux


def main():
    import argparse
    p = argparse.ArgumentParser(description="Sample tokens with the twin alone in its process (for its time and "
                                "peak memory); word ids from _moddm Generator.encode_prompt.")
    p.add_argument("--model", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "models", "default"))
    p.add_argument("--ids", type=int, nargs="*", default=[])
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--steps", type=int, default=0)
    p.add_argument("--guidance", type=float, default=None, help="default: the model's")
    p.add_argument("--truncation", type=float, default=None, help="default: the model's")
    p.add_argument("--count", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0, help="cores, as `moddm generate --threads` (default all)")
    a = p.parse_args()
    configure_generation_threads(a.threads)
    model = load(a.model)
    c = model.config
    schedule = Schedule(c["denoiser"]["num_codes"], c["denoiser"]["steps"])
    tokens = generate_tokens(model, schedule, a.ids, tokens_for_seconds(c, a.seconds), a.count, a.steps,
                             c["sampling"]["guidance"] if a.guidance is None else a.guidance,
                             c["sampling"]["truncation"] if a.truncation is None else a.truncation, a.seed)
    for row in tokens.tolist():
        print(" ".join(map(str, row)))


if __name__ == "__main__":
    main()
