# libFuzzer targets for the BVH and ASF/AMC parsers; need clang (-DCMAKE_CXX_COMPILER=clang++ -DMODDM_BUILD_FUZZ=ON).
# The parsers are compiled here, not linked from moddm_motion, so that they carry the fuzzer's
# coverage instrumentation and the sanitizers.
foreach(target bvh asf_amc)
  set(sources fuzz_${target}.cpp ${CMAKE_CURRENT_SOURCE_DIR}/../motion/bvh.cpp)
  if(target STREQUAL "asf_amc")
    list(APPEND sources ${CMAKE_CURRENT_SOURCE_DIR}/../motion/asf_amc.cpp)
  endif()
  add_executable(fuzz_${target} ${sources})
  target_include_directories(fuzz_${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/..)
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -g)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(fuzz_${target} PRIVATE Eigen3::Eigen)
endforeach()
