// Time to generate an 8-second motion (40 tokens) with a trained model: the denoiser's forward pass alone (one
// guided step), all T steps and 25-step strided sampling, with guidance (one batched pass of 2 rows per step) and
// without; then a 30-second prompt of five clauses, sampled in windows that each in-paint after the one before.
// Usage: bench_generate [MODEL_DIR (default models/default)] [--threads N (cores, as moddm generate; default all)]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "models/motion_generator.h"
#include "models/torch_runtime.h"

int main(int argc, char** argv) {
  std::string dir = "models/default";
  int threads = 0;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "--threads" && i + 1 < argc) threads = std::stoi(argv[++i]);
    else dir = a;
  }
  try {
    threads = moddm::configure_generation_threads(threads);
    auto generator = moddm::MotionGenerator::load(dir);
    const int64_t T = generator->schedule().steps();
    std::printf("model %s: T = %lld, %lld codes, denoiser width %lld x %lld layers; %d thread(s)\n", dir.c_str(),
                (long long)T, (long long)generator->config().denoiser.num_codes,
                (long long)generator->config().denoiser.width, (long long)generator->config().denoiser.layers, threads);
    std::printf("%-10s %-9s %-7s %10s %12s\n", "steps", "guidance", "count", "seconds", "ms/step");
    moddm::GenerationRequest warm;
    warm.prompt = "a person walks forward";
    warm.seconds = 8.0;
    warm.sampling.steps = 5;
    generator->generate(warm);  // first-call allocations out of the timings
    {
      // A second copy of the weights: the generator keeps its own model private.
      moddm::Vocabulary vocabulary;
      nlohmann::json manifest;
      moddm::MotionDiffusion model = moddm::load_diffusion(dir, vocabulary, manifest);
      torch::NoGradGuard no_grad;
      const int64_t L = generator->tokens_for_seconds(warm.seconds);
      moddm::TextCondition text;
      std::vector<moddm::CaptionFeatures> caption;
      if (model->reads_sentences()) {
        const auto encoder = moddm::SentenceEncoder::load(moddm::find_text_encoder(dir));
        caption = moddm::encode_captions(*encoder, {warm.prompt}, model->config().sentence->max_tokens);
        text = model->condition_sentences({&caption.front(), nullptr});
      } else {
        text = model->condition({generator->encode_prompt(warm.prompt).ids, {}});
      }
      auto x = torch::randint(0, generator->config().denoiser.num_codes, {2, L}, torch::kLong);
      auto t = torch::full({2}, T / 2, torch::kLong);
      auto valid = torch::ones({2, L}, torch::kBool);
      std::vector<double> ms;
      for (int i = 0; i < 31; ++i) {
        auto start = std::chrono::steady_clock::now();
        model->forward(x, t, valid, text);
        ms.push_back(1000.0 * std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
      }
      std::nth_element(ms.begin(), ms.begin() + 15, ms.end());
      std::printf("denoiser forward, 2 x %lld tokens (one guided step): %.2f ms (median of 31)\n", (long long)L, ms[15]);
    }
    for (int64_t steps : {T, int64_t(25)}) {
      for (double guidance : {4.0, 1.0}) {
        moddm::GenerationRequest req = warm;
        req.sampling.steps = steps;
        req.sampling.guidance = guidance;
        auto start = std::chrono::steady_clock::now();
        generator->generate(req);
        double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        std::printf("%-10lld %-9.1f %-7d %10.3f %12.2f\n", (long long)steps, guidance, 1, s, 1000.0 * s / double(steps));
      }
    }
    moddm::GenerationRequest chained = warm;
    chained.prompt = "a person walks forward, then runs forward, and then waves with the left hand; after that walks "
                     "backwards, afterwards bows";
    chained.seconds = 30.0;
    chained.sampling = generator->default_sampling();
    const size_t windows = generator->plan_windows(chained).size();
    auto start = std::chrono::steady_clock::now();
    generator->generate(chained);
    double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf("30 s, 5 clauses, %zu windows, T = %lld, the model's guidance: %.3f s\n", windows, (long long)T, s);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_generate: %s\n", e.what());
    return 1;
  }
  return 0;
}
