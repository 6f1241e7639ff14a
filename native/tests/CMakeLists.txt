find_package(GTest REQUIRED)
# One test binary per layer so that each layer's tests build and run alone.
set(MODDM_FIXTURES "${MODDM_SOURCE_DIR}/../shared/fixtures/humanml3d")
set(MODDM_SHARED_DATA "${MODDM_SOURCE_DIR}/../shared/data")
foreach(layer motion text dataset models training eval)
  file(GLOB TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/*.cpp)
  if(TEST_SOURCES)
    add_executable(${layer}_tests ${TEST_SOURCES})
    target_link_libraries(${layer}_tests PRIVATE moddm_${layer} GTest::gtest_main)
    if(layer STREQUAL "eval")
      target_link_libraries(eval_tests PRIVATE moddm_training)  # a trained evaluator as the tests' fixture
    endif()
    target_compile_definitions(${layer}_tests PRIVATE
      MODDM_FIXTURES="${MODDM_FIXTURES}" MODDM_SHARED_DATA="${MODDM_SHARED_DATA}"
      MODDM_SOURCE_DIR="${MODDM_SOURCE_DIR}" MODDM_PYTHON="${Python3_EXECUTABLE}")
    gtest_discover_tests(${layer}_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS native)
  endif()
endforeach()
