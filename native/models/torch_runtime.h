// LibTorch process settings shared by the CLI, the trainers and the Python module.
#pragma once

namespace moddm {

// Sets ATen's intra-op thread count (conv1d training is fastest with 2 on the project's 2-core machines) and,
// once per process, the inter-op pool to 1. threads <= 0 keeps the current setting.
void configure_torch_threads(int threads);

}  // namespace moddm
