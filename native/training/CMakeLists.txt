file(GLOB SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(moddm_training STATIC ${SOURCES})
target_link_libraries(moddm_training PUBLIC moddm_models moddm_dataset)
target_compile_options(moddm_training PRIVATE -Wall -Wextra)
