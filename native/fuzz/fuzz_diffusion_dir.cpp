// libFuzzer target: the diffusion half of a model directory, loaded as `moddm generate` loads a model. The input is
// diffusion.json, a line "#WEIGHTS", then the bytes of diffusion.pt (either part may be damaged or missing); beside
// them lies fuzz_model_dir's tiny tokenizer seed (2 codes, 4 frames per token, as the diffusion seed). Loading
// must succeed or throw std::runtime_error / std::invalid_argument (the errors that name the file and what to do),
// and a loaded model must generate valid codes and finite motion for a word of its vocabulary.
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <stdexcept>

#include "fuzz_util.h"
#include "models/motion_generator.h"

namespace {

std::string tokenizer_seed;

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  std::ifstream in(MODDM_FUZZ_TOKENIZER_SEED, std::ios::binary);
  tokenizer_seed.assign(std::istreambuf_iterator<char>(in), {});
  if (tokenizer_seed.empty()) {
    std::fprintf(stderr, "cannot read the tokenizer seed %s\n", MODDM_FUZZ_TOKENIZER_SEED);
    std::abort();
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const auto dir = moddm::fuzz::write_model_dir(data, size, moddm::kDiffusionManifest, moddm::kDiffusionWeights);
  moddm::fuzz::write_model_files(dir, reinterpret_cast<const uint8_t*>(tokenizer_seed.data()), tokenizer_seed.size(),
                                 moddm::kVqManifest, moddm::kVqWeights);
  try {
    const auto generator = moddm::MotionGenerator::load(dir.string());
    moddm::GenerationRequest request;
    request.prompt = generator->vocabulary().word(generator->vocabulary().size() - 1);
    request.seconds = generator->config().min_seconds();
    request.sampling = generator->default_sampling();
    request.sampling.steps = 2;  // the fewest a schedule has: every input is sampled, briefly
    const auto result = generator->generate(request);
    const int64_t codes = generator->config().denoiser.num_codes;
    if ((result.tokens < 0).any().item<bool>() || (result.tokens >= codes).any().item<bool>()) __builtin_trap();
    if (!torch::isfinite(result.features).all().item<bool>()) __builtin_trap();
  } catch (const std::runtime_error&) {
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
