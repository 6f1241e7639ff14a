// LibTorch process settings shared by the CLI, the trainers and the Python module.
#pragma once

namespace moddm {

// Sets ATen's intra-op thread count (conv1d training is fastest with 2 on the project's 2-core machines) and,
// once per process, the inter-op pool to 1. threads <= 0 keeps the current setting.
void configure_torch_threads(int threads);

// Generation's split of `cores` (<= 0: every core of the machine): one ATen thread and `cores` OpenBLAS threads.
// Nearly all of a sampling step is sgemm, which only BLAS threads split, and ATen threads beside them spin on the
// same cores. On the 2-core machine (8-s motion, T = 100, guided; docs/PERFORMANCE.md): ATen 1 + BLAS 2 1.84 s,
// ATen 2 + BLAS 1 2.62 s, 1 + 1 2.49 s, 2 + 2 7.41 s. Returns the BLAS thread count set.
int configure_generation_threads(int cores);

}  // namespace moddm
