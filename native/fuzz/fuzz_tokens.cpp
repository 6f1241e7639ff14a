// libFuzzer target: token files. The first byte picks the format (odd: JSON, even: whitespace-separated
// numbers); read_token_file must return a non-empty list or throw std::runtime_error.
#include <stdexcept>

#include "fuzz_util.h"
#include "motion/token_file.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const auto path = moddm::fuzz::scratch_dir() / (data[0] % 2 ? "tokens.json" : "tokens.txt");
  moddm::fuzz::write_file(path, reinterpret_cast<const char*>(data) + 1, size - 1);
  try {
    if (moddm::read_token_file(path.string()).empty()) __builtin_trap();
  } catch (const std::runtime_error&) {
  }
  return 0;
}
