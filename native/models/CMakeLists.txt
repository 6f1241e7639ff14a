file(GLOB SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(moddm_models STATIC ${SOURCES})
target_link_libraries(moddm_models PUBLIC moddm_motion moddm_text ${TORCH_LIBRARIES} ${CMAKE_DL_LIBS})
target_compile_options(moddm_models PRIVATE -Wall -Wextra)
