#include "models/quantizer.h"

namespace moddm {

QuantizerImpl::QuantizerImpl(int64_t codebook_size, int64_t code_dim, double decay)
    : codebook_size_(codebook_size), code_dim_(code_dim), decay_(decay) {
  if (codebook_size < 2 || code_dim < 1) throw std::invalid_argument("quantiser needs >= 2 codes of dim >= 1");
  codebook_ = register_buffer("codebook", torch::zeros({codebook_size, code_dim}));
  ema_count_ = register_buffer("ema_count", torch::zeros({codebook_size}));
  ema_sum_ = register_buffer("ema_sum", torch::zeros({codebook_size, code_dim}));
  initialised_ = register_buffer("initialised", torch::zeros({1}));
}

torch::Tensor QuantizerImpl::squared_distances(const torch::Tensor& flat) const {
  // ||x - c||^2 = ||x||^2 - 2 x.c + ||c||^2; ||x||^2 does not change the order.
  return codebook_.pow(2).sum(1).unsqueeze(0) - 2 * torch::matmul(flat, codebook_.t());
}

torch::Tensor QuantizerImpl::nearest(const torch::Tensor& flat) const { return squared_distances(flat).argmin(1); }

torch::Tensor QuantizerImpl::nearest_k(const torch::Tensor& flat, int64_t k) const {
  if (k < 1 || k > codebook_size_)
    throw std::invalid_argument("the number of nearest codes must be in [1, " + std::to_string(codebook_size_) +
                                "], got " + std::to_string(k));
  return std::get<1>(squared_distances(flat).topk(k, 1, /*largest=*/false, /*sorted=*/true));
}

torch::Tensor QuantizerImpl::lookup(const torch::Tensor& indices) const {
  return torch::embedding(codebook_, indices).permute({0, 2, 1});
}

torch::Tensor QuantizerImpl::random_rows(const torch::Tensor& flat, bool gather) const {
  const int64_t local = flat.size(0), ranks = shards_ ? shards_->world_size() : 1, n = local * ranks;
  torch::Tensor rows = n >= codebook_size_ ? torch::randperm(n, torch::kLong).narrow(0, 0, codebook_size_)
                                           : torch::randint(n, {codebook_size_}, torch::kLong);
  if (!gather) return {};
  if (ranks == 1) return flat.index_select(0, rows);
  // Each rank fills the picked rows it holds and leaves zeros elsewhere; the sum is the whole batch's pick.
  const int64_t first = shards_->rank() * local;
  torch::Tensor mine = (rows >= first) & (rows < first + local);
  torch::Tensor picked = torch::zeros({codebook_size_, code_dim_}, flat.options());
  picked.index_put_({mine}, flat.index_select(0, rows.masked_select(mine) - first));
  shards_->sum(picked);
  return picked;
}

void QuantizerImpl::initialise(const torch::Tensor& flat) {
  torch::NoGradGuard no_grad;
  codebook_.copy_(random_rows(flat, true));
  ema_sum_.copy_(codebook_);
  ema_count_.fill_(1.0);
  initialised_.fill_(1.0);
}

void QuantizerImpl::update_codebook(const torch::Tensor& flat, const torch::Tensor& indices) {
  torch::NoGradGuard no_grad;
  torch::Tensor onehot = torch::zeros({flat.size(0), codebook_size_}, flat.options());
  onehot.scatter_(1, indices.unsqueeze(1), 1.0);
  torch::Tensor count = onehot.sum(0);
  torch::Tensor sum = torch::matmul(onehot.t(), flat);
  if (shards_) {
    torch::Tensor both = torch::cat({count.unsqueeze(1), sum}, 1);
    shards_->sum(both);
    count = both.select(1, 0);
    sum = both.narrow(1, 1, code_dim_);
  }
  ema_count_.mul_(decay_).add_(count, 1.0 - decay_);
  ema_sum_.mul_(decay_).add_(sum, 1.0 - decay_);

  torch::Tensor alive = ema_count_ >= 1.0;
  // Dead codes restart from random encoder outputs of this batch as fresh codes with count 1.
  // Drawn even when every code is alive, so that the random stream stays the same; gathered only when used.
  const bool any_dead = !alive.all().item<bool>();
  torch::Tensor random_codes = random_rows(flat, any_dead);
  if (any_dead) {
    ema_sum_.copy_(torch::where(alive.unsqueeze(1), ema_sum_, random_codes));
    ema_count_.copy_(torch::where(alive, ema_count_, torch::ones_like(ema_count_)));
  }
  codebook_.copy_(ema_sum_ / ema_count_.unsqueeze(1));
}

QuantizerOutput QuantizerImpl::forward(const torch::Tensor& x) {
  const int64_t b = x.size(0), t = x.size(2);
  torch::Tensor flat = x.permute({0, 2, 1}).reshape({b * t, code_dim_});
  if (is_training() && !initialised()) initialise(flat.detach());
  torch::Tensor idx = nearest(flat.detach());

  QuantizerOutput out;
  torch::Tensor counts = torch::bincount(idx, {}, codebook_size_).to(torch::kFloat32);
  if (shards_ && is_training()) shards_->sum(counts);  // the whole batch's perplexity on every rank
  torch::Tensor p = counts / counts.sum();
  out.perplexity = torch::exp(-(p * torch::log(p + 1e-10)).sum());
  if (is_training()) update_codebook(flat.detach(), idx);

  torch::Tensor q = torch::embedding(codebook_, idx).detach();
  out.commitment = torch::mse_loss(flat, q);
  // Straight-through: forward uses the code, backward passes the gradient to the encoder output unchanged.
  torch::Tensor st = flat + (q - flat).detach();
  out.quantized = st.view({b, t, code_dim_}).permute({0, 2, 1});
  out.indices = idx.view({b, t});
  return out;
}

}  // namespace moddm
