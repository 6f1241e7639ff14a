find_package(Threads REQUIRED)
file(GLOB MOTION_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(moddm_motion STATIC ${MOTION_SOURCES})
target_include_directories(moddm_motion PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
# Dataset preparation writes captions through the text layer.
target_link_libraries(moddm_motion PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json moddm_text Threads::Threads)
target_compile_definitions(moddm_motion PUBLIC MODDM_DATA_DIR="${MODDM_DATA_DIR}")
target_compile_options(moddm_motion PRIVATE -Wall -Wextra)
