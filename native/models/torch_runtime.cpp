#include "models/torch_runtime.h"

#include <torch/torch.h>

#include <mutex>

namespace moddm {

void configure_torch_threads(int threads) {
  static std::once_flag interop_once;
  // set_num_interop_threads may only be called before any inter-op work, so only the first call tries it.
  std::call_once(interop_once, [] {
    try {
      at::set_num_interop_threads(1);
    } catch (const c10::Error&) {
    }
  });
  if (threads > 0) torch::set_num_threads(threads);
}

}  // namespace moddm
