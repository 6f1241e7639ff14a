// An 8-second guided generation at each model's own defaults (its steps, guidance and text reading, the sentence
// encoder included), the models compared in one process: runs alternate between them, so that the load of a
// shared machine falls on both alike. Prints medians and 90th percentiles and the ratio of the medians; then what
// the text reading alone costs per caption (the vocabulary lookup, or the sentence encoder's forward pass).
// Usage: bench_default_models MODEL_A MODEL_B [--runs 15] [--threads N (default 1)]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "models/motion_generator.h"
#include "models/torch_runtime.h"

namespace {

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

double quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[size_t(q * double(v.size() - 1) + 0.5)];
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> dirs;
  int runs = 15, threads = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--runs" && i + 1 < argc) runs = std::stoi(argv[++i]);
    else if (a == "--threads" && i + 1 < argc) threads = std::stoi(argv[++i]);
    else dirs.push_back(a);
  }
  if (dirs.size() != 2 || runs < 1) {
    std::fprintf(stderr, "usage: bench_default_models MODEL_A MODEL_B [--runs 15] [--threads N]\n");
    return 2;
  }
  try {
    threads = moddm::configure_generation_threads(threads);
    std::vector<std::shared_ptr<moddm::MotionGenerator>> generators;
    for (const std::string& dir : dirs) generators.push_back(moddm::MotionGenerator::load(dir));
    const std::vector<std::string> prompts = {"a person walks forward", "someone jogs in a circle",
                                              "a man waves with the right hand", "a woman jumps up and down"};
    std::vector<std::vector<double>> times(2), reading(2);
    for (int r = -1; r < runs; ++r)  // run -1 warms both up
      for (size_t m = 0; m < 2; ++m) {
        moddm::GenerationRequest request;
        request.prompt = prompts[size_t(r + 1) % prompts.size()];
        request.seconds = 8.0;
        request.sampling = generators[m]->default_sampling();
        request.sampling.seed = uint64_t(r + 2);
        const auto start = std::chrono::steady_clock::now();
        generators[m]->generate(request);
        const double s = seconds_since(start);
        const auto read_start = std::chrono::steady_clock::now();
        generators[m]->clause_coverage(request.prompt);  // the text read again (and, for sentences, the repertoire)
        const double read = seconds_since(read_start);
        if (r >= 0) {
          times[m].push_back(s);
          reading[m].push_back(read);
        }
      }
    std::printf("8-s guided generation at each model's defaults, %d runs each, alternating, %d thread(s)\n", runs, threads);
    for (size_t m = 0; m < 2; ++m) {
      const auto& c = generators[m]->config();
      std::printf("%-40s %s, T = %lld (%lld steps sampled), %lld layers, guidance %.1f: median %.3f s, p90 %.3f s; "
                  "reading a caption %.1f ms median\n",
                  dirs[m].c_str(), c.sentence ? "sentence encoder" : "own vocabulary", (long long)c.denoiser.steps,
                  (long long)moddm::sampling_steps(c.denoiser.steps, 0).size(), (long long)c.denoiser.layers,
                  c.default_guidance, quantile(times[m], 0.5), quantile(times[m], 0.9), 1000.0 * quantile(reading[m], 0.5));
    }
    std::printf("ratio of the medians, %s / %s: %.3f\n", dirs[1].c_str(), dirs[0].c_str(),
                quantile(times[1], 0.5) / quantile(times[0], 0.5));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_default_models: %s\n", e.what());
    return 1;
  }
  return 0;
}
