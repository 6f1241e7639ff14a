// EMA vector quantiser (T2M-GPT / VQ-VAE-2 style): nearest code by L2, codebook updated by exponential moving
// averages of assigned encoder outputs, dead codes reset to encoder outputs of the current batch.
#pragma once
#include <torch/torch.h>

#include <memory>

namespace moddm {

// Data-parallel training: each rank quantises a contiguous, equal share of the global batch, and the codebook
// update must see the whole batch so that every rank keeps the same codebook (training/distributed.h).
class BatchShards {
 public:
  virtual ~BatchShards() = default;
  virtual int rank() const = 0;
  virtual int world_size() const = 0;
  virtual void sum(torch::Tensor& t) const = 0;  // over all ranks, in place
};

struct QuantizerOutput {
  torch::Tensor quantized;   // (B, h, T): code vectors with straight-through gradients to the input
  torch::Tensor indices;     // (B, T) int64
  torch::Tensor commitment;  // scalar: mean ||x - sg(q)||^2
  torch::Tensor perplexity;  // scalar: exp(entropy of this batch's code usage)
};

class QuantizerImpl : public torch::nn::Module {
 public:
  QuantizerImpl(int64_t codebook_size, int64_t code_dim, double decay = 0.99);

  // x: (B, h, T) encoder output. In training mode also updates the codebook (EMA, dead-code reset).
  QuantizerOutput forward(const torch::Tensor& x);
  // Nearest code of each row of flat (N, h): (N,) int64.
  torch::Tensor nearest(const torch::Tensor& flat) const;
  // The k nearest codes of each row of flat (N, h), nearest first: (N, k) int64.
  torch::Tensor nearest_k(const torch::Tensor& flat, int64_t k) const;
  // (B, T) indices -> (B, h, T) code vectors.
  torch::Tensor lookup(const torch::Tensor& indices) const;
  // One EMA step on flat (N, h) inputs with their assigned codes; exposed for tests.
  void update_codebook(const torch::Tensor& flat, const torch::Tensor& indices);
  // Fills the codebook from flat (N, h) inputs (random rows, repeated when N < K).
  void initialise(const torch::Tensor& flat);
  // With shards, `flat` in forward, update_codebook and initialise is this rank's share of the global batch:
  // code counts and sums are summed over the ranks before the EMA step, and initial and restarted codes are
  // the rows one process would pick from the whole batch (same draw on every rank).
  void set_shards(std::shared_ptr<const BatchShards> shards) { shards_ = std::move(shards); }

  int64_t codebook_size() const { return codebook_size_; }
  int64_t code_dim() const { return code_dim_; }
  bool initialised() const { return initialised_.item<bool>(); }
  const torch::Tensor& codebook() const { return codebook_; }
  const torch::Tensor& ema_count() const { return ema_count_; }
  const torch::Tensor& ema_sum() const { return ema_sum_; }

 private:
  int64_t codebook_size_, code_dim_;
  double decay_;
  std::shared_ptr<const BatchShards> shards_;
  torch::Tensor codebook_, ema_count_, ema_sum_, initialised_;
  torch::Tensor squared_distances(const torch::Tensor& flat) const;  // (N, K), up to a per-row constant
  // K random rows of the (global) batch, repeated when it has fewer than K; undefined unless `gather`.
  torch::Tensor random_rows(const torch::Tensor& flat, bool gather) const;
};
TORCH_MODULE(Quantizer);

}  // namespace moddm
