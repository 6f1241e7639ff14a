// Data-parallel training over Gloo on loopback. Rank 0 runs in the test process; every other rank is this test
// binary started again with MODDM_DIST_WORKER describing its part (a process of its own: the ranks must not
// share LibTorch's global random generator).
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <thread>

#include "models/model_file.h"
#include "tiny_setup.h"
#include "training/distributed.h"
#include "training/train_diffusion.h"
#include "training/train_vq.h"

extern char** environ;

namespace moddm {
namespace {

constexpr const char* kWorkerVariable = "MODDM_DIST_WORKER";

// One rank's part of a run.
struct Job {
  std::string kind;  // "vq" or "diffusion"
  std::string data, model;
  int rank = 0, world = 1, port = 0;
  int64_t iterations = 20, batch = 8;
  bool resume = false;
  double timeout_s = 20;

  std::string encode() const {
    std::ostringstream os;
    os << kind << ' ' << data << ' ' << model << ' ' << rank << ' ' << world << ' ' << port << ' ' << iterations << ' '
       << batch << ' ' << resume << ' ' << timeout_s;
    return os.str();
  }
  static Job decode(const std::string& s) {
    Job j;
    std::istringstream is(s);
    is >> j.kind >> j.data >> j.model >> j.rank >> j.world >> j.port >> j.iterations >> j.batch >> j.resume >> j.timeout_s;
    return j;
  }
  DistributedOptions distributed() const {
    DistributedOptions d;
    d.world_size = world;
    d.rank = rank;
    d.master_port = port;
    d.timeout_s = timeout_s;
    return d;
  }
};

TrainVqOptions vq_options(const Job& j) {
  TrainVqOptions o;
  o.data_dir = j.data;
  o.model_dir = j.model;
  o.config.width = 16;
  o.config.code_dim = 8;
  o.config.codebook_size = 16;
  o.config.res_depth = 1;
  o.iterations = j.iterations;
  o.batch = j.batch;
  o.window = 32;
  o.lr = 2e-3;
  o.warmup = 5;
  o.threads = 1;
  o.val_every = 0;
  o.checkpoint_every = 0;
  o.resume = j.resume;
  o.distributed = j.distributed();
  return o;
}

TrainDiffusionOptions diffusion_options(const Job& j) {
  TrainDiffusionOptions o = TinySetup::options_for(j.data, j.model, j.iterations);
  o.batch = j.batch;
  o.val_every = 0;
  o.checkpoint_every = 0;
  o.resume = j.resume;
  o.distributed = j.distributed();
  return o;
}

// Where a worker leaves its codebook for the test to compare.
std::string codebook_file(const Job& j) { return j.model + "/codebook_rank" + std::to_string(j.rank) + ".pt"; }

// A worker's whole life: its job, then exit (0, or 3 with the error on stderr).
class WorkerEnvironment : public ::testing::Environment {
 public:
  void SetUp() override {
    const char* spec = std::getenv(kWorkerVariable);
    if (!spec) return;
    const Job j = Job::decode(spec);
    int rc = 0;
    try {
      if (j.kind == "vq") {
        torch::save(train_vq(vq_options(j)).codebook, codebook_file(j));
      } else {
        train_diffusion(diffusion_options(j));
      }
    } catch (const std::exception& e) {
      std::fprintf(stderr, "rank %d: %s\n", j.rank, e.what());
      rc = 3;
    }
    std::fflush(stderr);
    std::_Exit(rc);
  }
};
[[maybe_unused]] const auto* const kWorker = ::testing::AddGlobalTestEnvironment(new WorkerEnvironment);

int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr);
  socklen_t len = sizeof addr;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  ::close(fd);
  return ntohs(addr.sin_port);
}

pid_t spawn_rank(const Job& j) {
  const std::string exe = fs::read_symlink("/proc/self/exe").string();
  std::string variable = std::string(kWorkerVariable) + "=" + j.encode();
  std::vector<char*> env;
  for (char** e = environ; *e; ++e) env.push_back(*e);
  env.push_back(variable.data());
  env.push_back(nullptr);
  std::string arg0 = exe;
  char* argv[] = {arg0.data(), nullptr};
  pid_t pid = 0;
  if (posix_spawn(&pid, exe.c_str(), nullptr, nullptr, argv, env.data()) != 0) throw std::runtime_error("spawn failed");
  return pid;
}

int wait_rank(pid_t pid) {
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

// Runs `rank0` in this process while ranks 1.. run as workers of the same job.
template <class F>
void run_ranks(Job job, int world, F rank0) {
  job.world = world;
  job.port = free_port();
  std::vector<pid_t> workers;
  for (int r = 1; r < world; ++r) {
    Job w = job;
    w.rank = r;
    workers.push_back(spawn_rank(w));
  }
  job.rank = 0;
  rank0(job);
  for (pid_t pid : workers) EXPECT_EQ(wait_rank(pid), 0) << "a worker rank failed (its error is above)";
}

torch::serialize::InputArchive model_archive(const std::string& checkpoint) {
  torch::serialize::InputArchive archive, model;
  archive.load_from(checkpoint);
  archive.read("model", model);
  return model;
}

// Largest absolute difference of the two checkpoints' model tensors, and whether they are bitwise equal.
std::pair<double, bool> compare_models(const std::string& a, const std::string& b) {
  auto ma = model_archive(a), mb = model_archive(b);
  double worst = 0;
  bool equal = true;
  for (const std::string& key : ma.keys()) {
    torch::Tensor x, y;
    ma.read(key, x);
    mb.read(key, y);
    if (!x.is_floating_point()) {
      equal = equal && torch::equal(x, y);
      continue;
    }
    worst = std::max(worst, (x - y).abs().max().item<double>());
    equal = equal && torch::equal(x, y);
  }
  return {worst, equal};
}

TEST(DataParallel, TwoRanksOfHalfTheBatchTrainTheVqVaeAsOneRankWithTheWholeBatch) {
  TinySetup s;
  Job one{"vq", s.data.string(), (s.root / "one").string()};
  const TrainVqResult alone = train_vq(vq_options(one));
  Job two{"vq", s.data.string(), (s.root / "two").string()};
  TrainVqResult shared;
  run_ranks(two, 2, [&](const Job& j) { shared = train_vq(vq_options(j)); });
  EXPECT_EQ(shared.step, 20);
  // Every rank keeps the same codebook: its EMA statistics are summed over the ranks before each update.
  torch::Tensor other;
  torch::load(other, codebook_file(Job{"vq", "", two.model, 1}));
  EXPECT_TRUE(torch::equal(shared.codebook, other)) << "rank 1's codebook differs from rank 0's";
  EXPECT_TRUE(torch::allclose(shared.codebook, alone.codebook, 1e-4, 1e-5))
      << "max difference " << (shared.codebook - alone.codebook).abs().max().item<double>();
  const auto [worst, equal] = compare_models(one.model + "/" + kVqCheckpoint, two.model + "/" + kVqCheckpoint);
  EXPECT_LT(worst, 1e-4) << "2 ranks x 4 rows drifted from 1 rank x 8 rows after 20 steps";
}

TEST(DataParallel, TwoRanksOfHalfTheBatchTrainTheDiffusionAsOneRankWithTheWholeBatch) {
  TinySetup s;
  Job one{"diffusion", s.data.string(), s.tokenizer_copy("one").string()};
  one.batch = 16;
  train_diffusion(diffusion_options(one));
  Job two{"diffusion", s.data.string(), s.tokenizer_copy("two").string()};
  two.batch = 16;
  run_ranks(two, 2, [&](const Job& j) { EXPECT_EQ(train_diffusion(diffusion_options(j)).step, 20); });
  const auto [worst, equal] =
      compare_models(one.model + "/" + kDiffusionCheckpoint, two.model + "/" + kDiffusionCheckpoint);
  EXPECT_LT(worst, 1e-4) << "2 ranks x 8 rows drifted from 1 rank x 16 rows after 20 steps";
}

TEST(DataParallel, ResumeWithTwoRanksContinuesExactly) {
  TinySetup s;
  Job straight{"vq", s.data.string(), (s.root / "straight").string()};
  straight.iterations = 12;
  run_ranks(straight, 2, [&](const Job& j) { train_vq(vq_options(j)); });

  Job split = straight;
  split.model = (s.root / "split").string();
  run_ranks(split, 2, [&](const Job& j) {
    TrainVqOptions o = vq_options(j);
    std::atomic<bool> stop{false};
    o.stop = &stop;
    o.progress = [&stop](int64_t done, int64_t, const std::string&) {
      if (done == 5) stop = true;  // Ctrl-C on rank 0 stops every rank
      return true;
    };
    const TrainVqResult r = train_vq(o);
    EXPECT_TRUE(r.interrupted);
    EXPECT_EQ(r.step, 5);
  });
  split.resume = true;
  run_ranks(split, 2, [&](const Job& j) { EXPECT_EQ(train_vq(vq_options(j)).step, 12); });
  const auto [worst, equal] = compare_models(straight.model + "/" + kVqCheckpoint, split.model + "/" + kVqCheckpoint);
  EXPECT_TRUE(equal) << "stop + resume on 2 ranks differs from a straight run by up to " << worst;
}

// Rank 1 is killed (or frozen) once rank 0 has taken 3 steps: rank 0 must fail within the timeout, naming it.
void expect_clear_failure_when_rank_one(int signal) {
  TinySetup s;
  Job job{"vq", s.data.string(), (s.root / "model").string()};
  job.iterations = 400;
  job.timeout_s = 3;
  job.world = 2;
  job.port = free_port();
  Job worker = job;
  worker.rank = 1;
  const pid_t pid = spawn_rank(worker);
  TrainVqOptions o = vq_options(job);
  std::chrono::steady_clock::time_point signalled;
  o.progress = [&](int64_t done, int64_t, const std::string&) {
    if (done == 3) {
      ::kill(pid, signal);
      signalled = std::chrono::steady_clock::now();
    }
    return true;
  };
  std::string message;
  try {
    train_vq(o);
  } catch (const std::runtime_error& e) {
    message = e.what();
  }
  const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - signalled).count();
  ::kill(pid, SIGKILL);
  wait_rank(pid);
  EXPECT_NE(message.find("rank 1 of 2 stopped responding"), std::string::npos) << message;
  EXPECT_NE(message.find("within 3 s"), std::string::npos) << message;
  EXPECT_LT(waited, job.timeout_s + 3) << "rank 0 took " << waited << " s to notice";
}

TEST(DataParallel, AKilledRankMakesTheOthersFailWithinTheTimeout) { expect_clear_failure_when_rank_one(SIGKILL); }

TEST(DataParallel, AFrozenRankMakesTheOthersFailWithinTheTimeout) { expect_clear_failure_when_rank_one(SIGSTOP); }

TEST(DataParallel, RefusesWhatCannotWork) {
  TinySetup s;
  Job j{"vq", s.data.string(), (s.root / "model").string()};
  j.world = 2;
  j.batch = 7;
  j.port = free_port();
  const auto error = [](const std::function<void()>& f) {
    try {
      f();
    } catch (const std::exception& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(error([&] { train_vq(vq_options(j)); }).find("does not split evenly over --world-size 2"), std::string::npos);
  DistributedOptions d;
  d.backend = "nccl";
  EXPECT_NE(error([&] { d.validate(); }).find("built without NCCL"), std::string::npos);
  d.backend = "gloo";
  d.world_size = 2;
  d.rank = 2;
  EXPECT_NE(error([&] { d.validate(); }).find("--rank 2 is outside 0..1"), std::string::npos);
  // A rank alone at the rendezvous gives up after the timeout with what to check.
  d.rank = 1;
  d.master_port = free_port();
  d.timeout_s = 1;
  EXPECT_NE(error([&] { Distributed lonely(d); }).find("did not gather all 2 ranks within 1 s"), std::string::npos);
}

}  // namespace
}  // namespace moddm
