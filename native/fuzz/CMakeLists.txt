# libFuzzer targets for the parsers of outside input: BVH, ASF/AMC, .npy, token files, a prepared data set's
# text files (captions, labels.tsv, split lists), a source folder's captions.tsv and files.tsv, and the tokenizer
# and diffusion halves of model directories (manifest and weight archive).
# They need clang. Inside the main (gcc) build this folder is built as its own project with clang++ into
# build/fuzz, and each target runs for MODDM_FUZZ_SECONDS from its seeds as a ctest test (label fuzz).
# The parsers are compiled here, not linked from the moddm libraries, so that they carry the fuzzer's coverage
# instrumentation and the sanitizers (ASan + UBSan).
cmake_minimum_required(VERSION 3.18)

if(NOT CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR)
  set(MODDM_FUZZ_TARGETS bvh asf_amc npy tokens dataset_files source_tables model_dir diffusion_dir)
  # The test suite runs each target for a fixed number of inputs from its seeds (regression seeds included), from
  # -seed=1 and an emptied corpus: about a minute each on the project's 2-core machine, and the same inputs on
  # every machine, so the suite's result does not depend on how fast the machine is. MODDM_FUZZ_SECONDS > 0 fuzzes
  # for that long instead, keeping what it finds in build/fuzz/corpus; 0 only replays the seeds (docs/TESTING.md).
  set(MODDM_FUZZ_SECONDS "" CACHE STRING
      "empty: the suite's fixed input counts; N > 0: fuzz each target N seconds; 0: replay the seeds")
  set(fuzz_runs_bvh 1000000)
  set(fuzz_runs_asf_amc 350000)
  set(fuzz_runs_npy 150000)
  set(fuzz_runs_tokens 150000)
  set(fuzz_runs_dataset_files 60000)
  set(fuzz_runs_source_tables 45000)
  set(fuzz_runs_model_dir 90000)
  set(fuzz_runs_diffusion_dir 5000)
  find_program(MODDM_CLANGXX NAMES clang++ clang++-14)
  if(NOT MODDM_CLANGXX)
    # Shown as skipped, so that scripts/test.sh fails rather than passing without the fuzz runs.
    add_test(NAME fuzz_needs_clang COMMAND ${CMAKE_COMMAND} -E echo "SKIP: no clang++ for the libFuzzer targets")
    set_tests_properties(fuzz_needs_clang PROPERTIES LABELS fuzz SKIP_REGULAR_EXPRESSION "SKIP:")
    return()
  endif()
  include(ExternalProject)
  ExternalProject_Add(moddm_fuzz
    SOURCE_DIR ${CMAKE_CURRENT_SOURCE_DIR}
    BINARY_DIR ${CMAKE_BINARY_DIR}/fuzz
    CMAKE_ARGS -DCMAKE_CXX_COMPILER=${MODDM_CLANGXX} -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH=${CMAKE_PREFIX_PATH}
    BUILD_ALWAYS ON
    INSTALL_COMMAND "")
  foreach(target ${MODDM_FUZZ_TARGETS})
    if(MODDM_FUZZ_SECONDS STREQUAL "")
      set(fuzz_length -runs=${fuzz_runs_${target}} -seed=1)
      set(corpus ${CMAKE_BINARY_DIR}/fuzz/suite-corpus/${target})
      set(clear_corpus "rm -rf '${corpus}' && mkdir -p '${corpus}' && ")
    else()
      if(MODDM_FUZZ_SECONDS GREATER 0)
        set(fuzz_length -max_total_time=${MODDM_FUZZ_SECONDS} -seed=1)
      else()
        set(fuzz_length -runs=0)
      endif()
      set(corpus ${CMAKE_BINARY_DIR}/fuzz/corpus/${target})
      set(clear_corpus "mkdir -p '${corpus}' && ")
    endif()
    set(options "")
    set(rss_limit_mb 3072)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/seeds/${target}.dict)
      list(APPEND options -dict=${CMAKE_CURRENT_SOURCE_DIR}/seeds/${target}.dict)
    endif()
    # New inputs go to the corpus in the build tree; the seeds in the source tree stay as committed.
    list(JOIN fuzz_length " " fuzz_length_words)
    list(JOIN options " " option_words)
    add_test(NAME fuzz_${target}
      COMMAND sh -c "${clear_corpus}exec '${CMAKE_BINARY_DIR}/fuzz/fuzz_${target}' ${fuzz_length_words} -timeout=20 \
-rss_limit_mb=${rss_limit_mb} -malloc_limit_mb=${rss_limit_mb} -print_final_stats=1 ${option_words} '${corpus}' \
'${CMAKE_CURRENT_SOURCE_DIR}/seeds/${target}'"
      WORKING_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
    # ASan's quarantine of freed memory, not live data, would pass the RSS limit when models of a few hundred MB
    # (widths up to the config's limits) are built and freed input after input. Leaks are checked after each input
    # (libFuzzer's -detect_leaks, on by default) and at exit (ASan's); LibTorch's own leak on damaged archives is
    # suppressed (lsan_libtorch.supp).
    set_tests_properties(fuzz_${target} PROPERTIES LABELS fuzz TIMEOUT 900 ENVIRONMENT
      "ASAN_OPTIONS=quarantine_size_mb=64;LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan_libtorch.supp")
  endforeach()
  return()
endif()

project(moddm_fuzz LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3 REQUIRED)
find_package(Torch REQUIRED)
set(native ${CMAKE_CURRENT_SOURCE_DIR}/..)

function(fuzz_target name)
  add_executable(fuzz_${name} fuzz_${name}.cpp ${ARGN})
  target_include_directories(fuzz_${name} PRIVATE ${native} ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -g -O1)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(fuzz_${name} PRIVATE Eigen3::Eigen nlohmann_json::nlohmann_json)
endfunction()

fuzz_target(bvh ${native}/motion/bvh.cpp)
fuzz_target(asf_amc ${native}/motion/bvh.cpp ${native}/motion/asf_amc.cpp)
fuzz_target(npy ${native}/motion/npy.cpp)
fuzz_target(tokens ${native}/motion/token_file.cpp)
fuzz_target(dataset_files ${native}/dataset/dataset_files.cpp)
fuzz_target(source_tables ${native}/dataset/source_tables.cpp)
fuzz_target(model_dir ${native}/models/vqvae.cpp ${native}/models/quantizer.cpp ${native}/models/model_file.cpp
            ${native}/models/weight_archive.cpp)
find_package(ZLIB REQUIRED)  # weight_archive.cpp
target_link_libraries(fuzz_model_dir PRIVATE ${TORCH_LIBRARIES} ZLIB::ZLIB)
file(GLOB text_sources ${native}/text/*.cpp)
fuzz_target(diffusion_dir ${native}/models/motion_generator.cpp ${native}/models/motion_diffusion.cpp
            ${native}/models/timeline.cpp ${native}/models/sentence_condition.cpp ${native}/models/sentence_encoder.cpp
            ${native}/models/repertoire.cpp ${native}/models/text_encoder.cpp
            ${native}/models/denoiser.cpp ${native}/models/diffusion_sampler.cpp ${native}/models/diffusion_schedule.cpp
            ${native}/models/vqvae.cpp ${native}/models/quantizer.cpp ${native}/models/model_file.cpp
            ${native}/models/weight_archive.cpp
            ${native}/motion/ground_placement.cpp ${native}/motion/skeleton.cpp ${native}/motion/progress.cpp
            ${text_sources})
target_compile_definitions(fuzz_diffusion_dir PRIVATE MODDM_DATA_DIR="${native}/data"
                           MODDM_FUZZ_TOKENIZER_SEED="${CMAKE_CURRENT_SOURCE_DIR}/seeds/model_dir/tiny_fp16_tokenizer")
find_package(ICU REQUIRED COMPONENTS uc)  # the word-piece tokenizer among the text sources
target_link_libraries(fuzz_diffusion_dir PRIVATE ${TORCH_LIBRARIES} ICU::uc ZLIB::ZLIB)
