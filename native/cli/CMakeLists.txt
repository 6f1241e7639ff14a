file(GLOB SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(moddm ${SOURCES})
target_link_libraries(moddm PRIVATE moddm_eval moddm_training)
target_compile_options(moddm PRIVATE -Wall -Wextra)
