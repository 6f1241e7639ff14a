find_package(Threads REQUIRED)
file(GLOB SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(moddm_dataset STATIC ${SOURCES})
# Preparation writes captions through the text layer; a split in memory is a LibTorch tensor.
target_link_libraries(moddm_dataset PUBLIC moddm_motion moddm_text ${TORCH_LIBRARIES} Threads::Threads)
target_compile_options(moddm_dataset PRIVATE -Wall -Wextra)
