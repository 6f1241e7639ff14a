file(GLOB SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(moddm_training STATIC ${SOURCES})
# The evaluator's networks come from eval; data-parallel training uses LibTorch's c10d with the Gloo backend
# (ProcessGroupGloo and TCPStore are exported by libtorch_cpu, whose CMake config defines USE_C10D_GLOO; their
# headers need gloo's, from libgloo-dev).
find_library(GLOO_LIBRARY gloo REQUIRED)
target_link_libraries(moddm_training PUBLIC moddm_models moddm_dataset moddm_eval PRIVATE ${GLOO_LIBRARY})
target_compile_options(moddm_training PRIVATE -Wall -Wextra)
