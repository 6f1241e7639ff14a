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
# 2.12 is the first pybind11 whose modules work with NumPy 1 and 2 and build for CPython 3.13; Debian 12 ships
# 2.10, so scripts/python_envs.sh installs PyPI's and scripts/build.sh passes its pybind11_DIR.
find_package(pybind11 2.12 CONFIG REQUIRED)
# Blender 3.4-5.0 run CPython 3.11, 5.1 and later 3.13: the module is built for Python3_EXECUTABLE and, side by
# side with its own extension suffix, for this second interpreter (scripts/build.sh gives it pyenv's 3.13).
set(MODDM_SECOND_PYTHON "" CACHE FILEPATH "Another CPython minor version to build _moddm for (empty: none)")
if(MODDM_SECOND_PYTHON)
  # FindPython (prefix Python, not Python3) keeps this interpreter's headers and suffix apart from the first's.
  set(Python_EXECUTABLE ${MODDM_SECOND_PYTHON})
  find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
  if(Python_VERSION_MINOR EQUAL Python3_VERSION_MINOR)
    message(FATAL_ERROR "MODDM_SECOND_PYTHON (${Python_EXECUTABLE}) has the minor version of ${Python3_EXECUTABLE}")
  endif()
endif()

# Data files (skeleton presets, phrase tables) are found next to the binaries or in the source tree.
set(MODDM_DATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/native/data")
set(MODDM_SOURCE_DIR "${CMAKE_CURRENT_SOURCE_DIR}")

enable_testing()
add_subdirectory(native)
add_subdirectory(tests)
add_subdirectory(blender_tests)
add_subdirectory(bench)
