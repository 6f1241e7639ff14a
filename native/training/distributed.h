// Data-parallel training over PyTorch's c10d: a TCPStore rendezvous and a Gloo process group. Every rank draws
// the same global batch from the same seeded samplers and computes its contiguous share of the rows; gradients
// are averaged by bucketed all-reduce after backward, so that every rank takes the same optimiser step and N
// ranks with a global batch B train as one process with batch B. Only rank 0 writes checkpoints, logs and
// progress. World size 1 (the default) runs without any communication.
#pragma once
#include <torch/torch.h>

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "models/quantizer.h"

namespace c10d {
class ProcessGroup;
class Store;
}  // namespace c10d

namespace moddm {

struct DistributedOptions {
  int world_size = 1;
  int rank = 0;
  std::string master_addr = "127.0.0.1";  // where rank 0 serves the rendezvous store
  int master_port = 29500;
  double timeout_s = 300;  // a rank silent this long (dead, stopped, unreachable) fails the others' step
  // Only "gloo" is built into this LibTorch (Debian's is CPU only, without NCCL); anything else is refused.
  std::string backend = "gloo";

  void validate() const;
  // The launcher variables WORLD_SIZE, RANK, MASTER_ADDR, MASTER_PORT (torchrun, Slurm scripts) where set;
  // the defaults above otherwise. Flags given on the command line override what this returns.
  static DistributedOptions from_environment();
  std::string describe() const;  // "rank 1 of 2 (gloo, rendezvous 127.0.0.1:29500)"
  // Throws unless a global batch of `batch` rows splits evenly over the ranks, so that averaging the ranks'
  // mean losses gives the whole batch's mean.
  void check_batch(int64_t batch) const;
};

// One per training run. Collectives must be called in the same order on every rank; each fails with an error
// naming the silent rank after the timeout instead of hanging.
class Distributed : public BatchShards {
 public:
  // World size 1 needs no rendezvous; otherwise waits up to the timeout for every rank to join.
  explicit Distributed(const DistributedOptions& options = {});
  ~Distributed() override;
  Distributed(const Distributed&) = delete;
  Distributed& operator=(const Distributed&) = delete;

  int rank() const override { return options_.rank; }
  int world_size() const override { return options_.world_size; }
  bool is_main() const { return options_.rank == 0; }
  const DistributedOptions& options() const { return options_; }

  // This rank's rows [begin, end) of a global batch (DistributedOptions::check_batch).
  std::pair<int64_t, int64_t> shard(int64_t batch) const;
  torch::Tensor shard_rows(const torch::Tensor& global) const;  // dim 0 narrowed to shard()

  // Sums the ranks' tensors in place (float, double or integer; contiguous).
  void sum(torch::Tensor& t) const override;
  std::vector<double> sum(const std::vector<double>& values) const;
  bool any(bool flag) const;  // true on every rank when it is true on one
  // The rows of the whole batch, in rank order, from each rank's contiguous share (dim 0).
  torch::Tensor gather_rows(const torch::Tensor& local, int64_t global_rows) const;
  // Averages the gradients of `parameters` over the ranks: flattened into buckets of at most bucket_bytes,
  // all buckets in flight at once, after backward. A parameter without a gradient on a rank counts as zero
  // there (a caption never dropped in that rank's rows leaves the null caption without one).
  void average_gradients(const std::vector<torch::Tensor>& parameters) const;

  // The bytes of one all-reduce of these parameters' gradients (what average_gradients sends, per step).
  static int64_t gradient_bytes(const std::vector<torch::Tensor>& parameters);
  static constexpr int64_t kBucketBytes = 25 << 20;  // as PyTorch DDP's default bucket_cap_mb

 private:
  void wait(const std::string& what, const std::function<void()>& collective) const;
  DistributedOptions options_;
  c10::intrusive_ptr<c10d::Store> store_;
  c10::intrusive_ptr<c10d::ProcessGroup> group_;
};

}  // namespace moddm
