cmake_minimum_required(VERSION 3.18)
project(moddm LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(MODDM_BUILD_TESTS "Build the GoogleTest suites" ON)
option(MODDM_BUILD_FUZZ "Build the libFuzzer targets with clang++ (native/fuzz) and run them in ctest" ON)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3 REQUIRED)
find_package(Torch REQUIRED)
find_package(Python3 COMPONENTS Interpreter Development.Module REQUIRED)
find_package(pybind11 CONFIG REQUIRED)

# Data files (skeleton presets, phrase tables) are found next to the binaries or in the source tree.
set(MODDM_DATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/native/data")
set(MODDM_SOURCE_DIR "${CMAKE_CURRENT_SOURCE_DIR}")

enable_testing()
add_subdirectory(native)
add_subdirectory(tests)
add_subdirectory(blender_tests)
add_subdirectory(bench)
