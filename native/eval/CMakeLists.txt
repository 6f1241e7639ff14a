file(GLOB SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(moddm_eval STATIC ${SOURCES})
target_link_libraries(moddm_eval PUBLIC moddm_models moddm_dataset)
target_compile_options(moddm_eval PRIVATE -Wall -Wextra)
