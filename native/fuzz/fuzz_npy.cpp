// libFuzzer target: read_npy must return or throw std::runtime_error on any file, and what it returns must be
// consistent (as many values as its shape holds) and survive writing and reading back.
#include <stdexcept>

#include "fuzz_util.h"
#include "motion/npy.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const auto dir = moddm::fuzz::scratch_dir();
  const std::string path = moddm::fuzz::write_file(dir / "in.npy", reinterpret_cast<const char*>(data), size);
  moddm::NpyArray a;
  try {
    a = moddm::read_npy(path);
  } catch (const std::runtime_error&) {
    return 0;
  }
  if (a.size() != static_cast<int64_t>(a.data.size())) __builtin_trap();
  moddm::write_npy((dir / "out.npy").string(), a, moddm::NpyDtype::Float64);
  const moddm::NpyArray b = moddm::read_npy((dir / "out.npy").string());
  if (b.shape != a.shape || b.data.size() != a.data.size()) __builtin_trap();
  return 0;
}
