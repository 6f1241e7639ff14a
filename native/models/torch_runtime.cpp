#include "models/torch_runtime.h"

#include <dlfcn.h>
#include <torch/torch.h>

#include <algorithm>
#include <mutex>
#include <thread>

namespace moddm {
namespace {

// Debian's LibTorch calls BLAS through libblas.so.3; when that is OpenBLAS its own thread pool spins next to
// ATen's OpenMP threads, and the oversubscription makes dilated conv1d 10-20x slower. With ATen threads > 1,
// OpenBLAS runs single-threaded inside each of them.
void configure_openblas_threads(int threads) {
  void* blas = dlopen("libblas.so.3", RTLD_NOW | RTLD_NOLOAD);
  if (!blas) return;
  using SetThreads = void (*)(int);
  if (auto set = reinterpret_cast<SetThreads>(dlsym(blas, "openblas_set_num_threads"))) set(threads);
  dlclose(blas);
}

}  // namespace

void configure_torch_threads(int threads) {
  static std::once_flag interop_once;
  // set_num_interop_threads may only be called before any inter-op work, so only the first call tries it.
  std::call_once(interop_once, [] {
    try {
      at::set_num_interop_threads(1);
    } catch (const c10::Error&) {
    }
  });
  if (threads > 0) {
    torch::set_num_threads(threads);
    configure_openblas_threads(threads > 1 ? 1 : 2);
  }
}

int configure_generation_threads(int cores) {
  if (cores <= 0) cores = std::max(1u, std::thread::hardware_concurrency());
  configure_torch_threads(1);
  configure_openblas_threads(cores);
  return cores;
}

}  // namespace moddm
