#include "training/distributed.h"

#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#include <cstdlib>
#include <stdexcept>

namespace moddm {
namespace {

std::string format_seconds(double s) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", s);
  return buf;
}

int env_int(const char* name, int fallback) {
  const char* v = std::getenv(name);
  if (!v || !*v) return fallback;
  char* end = nullptr;
  const long x = std::strtol(v, &end, 10);
  if (*end != '\0') throw std::invalid_argument(std::string("environment variable ") + name + "=" + v + " is not a whole number");
  return static_cast<int>(x);
}

bool loopback(const std::string& host) { return host == "localhost" || host.rfind("127.", 0) == 0; }

}  // namespace

void DistributedOptions::validate() const {
  if (backend == "nccl")
    throw std::invalid_argument("--backend nccl: this LibTorch is built without NCCL (Debian's CPU build); use gloo");
  if (backend != "gloo") throw std::invalid_argument("--backend " + backend + " is unknown; the one built in is gloo");
  if (world_size < 1) throw std::invalid_argument("--world-size must be at least 1, got " + std::to_string(world_size));
  if (rank < 0 || rank >= world_size)
    throw std::invalid_argument("--rank " + std::to_string(rank) + " is outside 0.." + std::to_string(world_size - 1) +
                                " for --world-size " + std::to_string(world_size));
  if (world_size == 1) return;  // one process meets nobody: the rendezvous settings do not matter
  if (master_port < 1 || master_port > 65535)
    throw std::invalid_argument("the rendezvous port must be in 1..65535, got " + std::to_string(master_port));
  if (master_addr.empty()) throw std::invalid_argument("the rendezvous host (--master HOST:PORT) is empty");
  if (!(timeout_s > 0)) throw std::invalid_argument("--dist-timeout must be a positive number of seconds");
}

DistributedOptions DistributedOptions::from_environment() {
  DistributedOptions o;
  o.world_size = env_int("WORLD_SIZE", o.world_size);
  o.rank = env_int("RANK", o.rank);
  if (const char* addr = std::getenv("MASTER_ADDR"); addr && *addr) o.master_addr = addr;
  o.master_port = env_int("MASTER_PORT", o.master_port);
  return o;
}

std::string DistributedOptions::describe() const {
  return "rank " + std::to_string(rank) + " of " + std::to_string(world_size) + " (" + backend + ", rendezvous " +
         master_addr + ":" + std::to_string(master_port) + ")";
}

Distributed::Distributed(const DistributedOptions& options) : options_(options) {
  options_.validate();
  if (options_.world_size == 1) return;
  const auto timeout = std::chrono::milliseconds(static_cast<int64_t>(options_.timeout_s * 1000));
  const std::string where = options_.master_addr + ":" + std::to_string(options_.master_port);
  try {
    c10d::TCPStoreOptions so;
    so.port = static_cast<uint16_t>(options_.master_port);
    so.isServer = options_.rank == 0;
    so.numWorkers = options_.world_size;
    so.waitWorkers = true;
    so.timeout = timeout;
    store_ = c10::make_intrusive<c10d::TCPStore>(options_.master_addr, so);
    auto go = c10d::ProcessGroupGloo::Options::create(timeout);
    if (loopback(options_.master_addr))
      go->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
    else if (const char* iface = std::getenv("GLOO_SOCKET_IFNAME"); iface && *iface)
      go->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(iface));
    else
      go->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    group_ = c10::make_intrusive<c10d::ProcessGroupGloo>(store_, options_.rank, options_.world_size, go);
  } catch (const std::exception& e) {
    throw std::runtime_error(options_.describe() + ": the rendezvous at " + where + " did not gather all " +
                             std::to_string(options_.world_size) + " ranks within " +
                             format_seconds(options_.timeout_s) +
                             " s (start every rank with the same --world-size and --master; rank 0 serves the "
                             "port, which must be free): " + std::string(e.what()).substr(0, 300));
  }
}

Distributed::~Distributed() = default;

void Distributed::wait(const std::string& what, const std::function<void()>& collective) const {
  try {
    collective();
  } catch (const std::exception& e) {
    const std::string others = options_.world_size == 2 ? "rank " + std::to_string(1 - options_.rank) + " of 2"
                                                        : "a rank of " + std::to_string(options_.world_size);
    throw std::runtime_error(others + " stopped responding (" + what + " on rank " + std::to_string(options_.rank) +
                             " failed or got no answer within " + format_seconds(options_.timeout_s) +
                             " s, --dist-timeout); check that rank's output, then start every rank again with "
                             "--resume. Gloo said: " + std::string(e.what()).substr(0, 300));
  }
}

void DistributedOptions::check_batch(int64_t batch) const {
  if (batch % world_size != 0)
    throw std::invalid_argument("--batch " + std::to_string(batch) + " does not split evenly over --world-size " +
                                std::to_string(world_size) +
                                ": every rank trains an equal share of the global batch; use a multiple of " +
                                std::to_string(world_size));
}

std::pair<int64_t, int64_t> Distributed::shard(int64_t batch) const {
  options_.check_batch(batch);
  const int64_t share = batch / options_.world_size;
  return {options_.rank * share, (options_.rank + 1) * share};
}

torch::Tensor Distributed::shard_rows(const torch::Tensor& global) const {
  if (options_.world_size == 1) return global;
  const auto [begin, end] = shard(global.size(0));
  return global.narrow(0, begin, end - begin);
}

void Distributed::sum(torch::Tensor& t) const {
  if (options_.world_size == 1) return;
  TORCH_CHECK(t.is_contiguous(), "Distributed::sum needs a contiguous tensor");
  std::vector<at::Tensor> tensors{t};
  wait("an all-reduce", [&] { group_->allreduce(tensors)->wait(); });
}

std::vector<double> Distributed::sum(const std::vector<double>& values) const {
  if (options_.world_size == 1 || values.empty()) return values;
  torch::Tensor t = torch::tensor(values, torch::kFloat64);
  sum(t);
  return std::vector<double>(t.data_ptr<double>(), t.data_ptr<double>() + t.numel());
}

bool Distributed::any(bool flag) const {
  if (options_.world_size == 1) return flag;
  torch::Tensor t = torch::tensor({flag ? 1 : 0}, torch::kInt32);
  sum(t);
  return t.item<int>() > 0;
}

torch::Tensor Distributed::gather_rows(const torch::Tensor& local, int64_t global_rows) const {
  if (options_.world_size == 1) return local;
  const auto [begin, end] = shard(global_rows);
  TORCH_CHECK(local.size(0) == end - begin, "gather_rows: this rank holds ", local.size(0), " rows, its share is ",
              end - begin);
  std::vector<int64_t> shape = local.sizes().vec();
  shape[0] = global_rows;
  // Zeros elsewhere: the sum over ranks is each row exactly as its rank had it.
  torch::Tensor all = torch::zeros(shape, local.options());
  all.narrow(0, begin, end - begin).copy_(local.detach());
  sum(all);
  return all;
}

int64_t Distributed::gradient_bytes(const std::vector<torch::Tensor>& parameters) {
  int64_t bytes = 0;
  for (const auto& p : parameters)
    if (p.requires_grad()) bytes += p.numel() * static_cast<int64_t>(p.element_size());
  return bytes;
}

void Distributed::average_gradients(const std::vector<torch::Tensor>& parameters) const {
  if (options_.world_size == 1) return;
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> trained;
  for (const auto& p : parameters)
    if (p.requires_grad()) trained.push_back(p);
  // Buckets in parameter order, the same on every rank: collectives must match one to one.
  std::vector<std::vector<size_t>> buckets(1);
  int64_t bytes = 0;
  for (size_t i = 0; i < trained.size(); ++i) {
    const int64_t b = trained[i].numel() * static_cast<int64_t>(trained[i].element_size());
    if (!buckets.back().empty() && bytes + b > kBucketBytes) buckets.emplace_back(), bytes = 0;
    buckets.back().push_back(i);
    bytes += b;
  }
  // How many ranks have each gradient: one that none has stays undefined, so the optimiser skips it as it
  // would in one process.
  torch::Tensor have = torch::empty({static_cast<int64_t>(trained.size())}, torch::kInt32);
  for (size_t i = 0; i < trained.size(); ++i) have[i] = trained[i].grad().defined() ? 1 : 0;
  std::vector<torch::Tensor> flat;
  std::vector<c10::intrusive_ptr<c10d::Work>> work;
  wait("the gradient all-reduce", [&] {
    std::vector<at::Tensor> counts{have};
    work.push_back(group_->allreduce(counts));
    for (const auto& bucket : buckets) {
      std::vector<torch::Tensor> parts;
      for (size_t i : bucket) {
        const torch::Tensor& g = trained[i].grad();
        parts.push_back(g.defined() ? g.reshape(-1) : torch::zeros({trained[i].numel()}, trained[i].options()));
      }
      flat.push_back(torch::cat(parts));
      std::vector<at::Tensor> one{flat.back()};
      work.push_back(group_->allreduce(one));
    }
    for (auto& w : work) w->wait();
  });
  const double scale = 1.0 / options_.world_size;
  for (size_t k = 0; k < buckets.size(); ++k) {
    int64_t offset = 0;
    for (size_t i : buckets[k]) {
      torch::Tensor& p = trained[i];
      if (have[i].item<int>() == 0) {
        offset += p.numel();
        continue;
      }
      torch::Tensor g = flat[k].narrow(0, offset, p.numel()).view(p.sizes()).mul_(scale);
      if (p.grad().defined())
        p.mutable_grad().copy_(g);
      else
        p.mutable_grad() = g.clone();
      offset += p.numel();
    }
  }
}

}  // namespace moddm
