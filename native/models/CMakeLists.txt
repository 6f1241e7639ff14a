file(GLOB SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(moddm_models STATIC ${SOURCES})
find_package(ZLIB REQUIRED)  # weight_archive.cpp inflates the TorchScript source it checks
target_link_libraries(moddm_models PUBLIC moddm_motion moddm_text ${TORCH_LIBRARIES} ${CMAKE_DL_LIBS} PRIVATE ZLIB::ZLIB)
target_compile_options(moddm_models PRIVATE -Wall -Wextra)
