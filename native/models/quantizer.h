// EMA vector quantiser (T2M-GPT / VQ-VAE-2 style): nearest code by L2, codebook updated by exponential moving
// averages of assigned encoder outputs, dead codes reset to encoder outputs of the current batch.
#pragma once
#include <torch/torch.h>

namespace moddm {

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

  int64_t codebook_size() const { return codebook_size_; }
  int64_t code_dim() const { return code_dim_; }
  bool initialised() const { return initialised_.item<bool>(); }
  const torch::Tensor& codebook() const { return codebook_; }
  const torch::Tensor& ema_count() const { return ema_count_; }
  const torch::Tensor& ema_sum() const { return ema_sum_; }

 private:
  int64_t codebook_size_, code_dim_;
  double decay_;
  torch::Tensor codebook_, ema_count_, ema_sum_, initialised_;
  torch::Tensor squared_distances(const torch::Tensor& flat) const;  // (N, K), up to a per-row constant
};
TORCH_MODULE(Quantizer);

}  // namespace moddm
