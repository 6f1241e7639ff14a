# Layers, each readable alone:
#   motion   - skeleton, feature codec, BVH, .npy, dataset preparation (Eigen, no LibTorch)
#   text     - caption tokenizer, vocabulary, WordNet lexicon, caption phrase tables (no LibTorch)
#   models   - VQ-VAE, diffusion, text encoder, model files (LibTorch)
#   training - training loops for the models
#   eval     - evaluator and metrics
#   python   - pybind11 module
#   cli      - the `moddm` command-line tool
add_subdirectory(motion)
add_subdirectory(text)
add_subdirectory(models)
add_subdirectory(training)
add_subdirectory(eval)
add_subdirectory(python)
add_subdirectory(cli)
if(MODDM_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(MODDM_BUILD_FUZZ)
  add_subdirectory(fuzz)
endif()
