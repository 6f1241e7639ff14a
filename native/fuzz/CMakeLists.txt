# libFuzzer target for the BVH parser; needs clang (-DCMAKE_CXX_COMPILER=clang++ -DMODDM_BUILD_FUZZ=ON).
# bvh.cpp is compiled here, not linked from moddm_motion, so that it carries the fuzzer's coverage
# instrumentation and the sanitizers.
add_executable(fuzz_bvh fuzz_bvh.cpp ${CMAKE_CURRENT_SOURCE_DIR}/../motion/bvh.cpp)
target_include_directories(fuzz_bvh PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_compile_options(fuzz_bvh PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -g)
target_link_options(fuzz_bvh PRIVATE -fsanitize=fuzzer,address,undefined)
target_link_libraries(fuzz_bvh PRIVATE Eigen3::Eigen)
