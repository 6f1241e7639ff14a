// libFuzzer target: a tokenizer model directory. The input is vqvae.json, a line "#WEIGHTS", then the bytes
// of vqvae.pt (either part may be damaged or missing); MotionTokenizer::load must load it or throw
// std::runtime_error / std::invalid_argument (the errors that name the file and what to do; anything else, such
// as a raw c10::Error or JSON exception, ends the run as a crash), and a loaded tokenizer must decode to finite
// motion.
#include <stdexcept>

#include "fuzz_util.h"
#include "models/vqvae.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const auto dir = moddm::fuzz::write_model_dir(data, size, moddm::kVqManifest, moddm::kVqWeights);
  try {
    const auto tokenizer = moddm::MotionTokenizer::load(dir.string());
    const auto motion = tokenizer.decode({0, tokenizer.codebook_size() - 1});
    if (!motion.allFinite()) __builtin_trap();
  } catch (const std::runtime_error&) {
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
