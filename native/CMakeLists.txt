# Layers, each readable alone:
#   motion   - skeleton, feature codec, single-motion files: BVH, ASF/AMC, .npy, tokens (Eigen, no LibTorch)
#   text     - caption tokenizer, vocabulary, WordNet lexicon, caption phrase tables (no LibTorch)
#   dataset  - prepared data sets (HumanML3D layout, labels.tsv, captions) and the source folders `moddm prepare`
#              reads; a split in memory (motion + text, LibTorch tensors)
#   models   - VQ-VAE, diffusion, text encoder, model files (LibTorch)
#   training - training loops for the models (models + dataset)
#   eval     - evaluator and metrics (models + dataset)
#   python   - pybind11 module
#   cli      - the `moddm` command-line tool
add_subdirectory(motion)
add_subdirectory(text)
add_subdirectory(dataset)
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
