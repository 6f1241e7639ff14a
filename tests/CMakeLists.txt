# One ctest entry per pytest file, so that a file whose tests skip (exit 77, conftest.py) shows as skipped.
file(GLOB PYTEST_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.py)
foreach(test_file ${PYTEST_FILES})
  get_filename_component(name ${test_file} NAME_WE)
  add_test(NAME pytest_${name}
    COMMAND ${Python3_EXECUTABLE} -m pytest -q -rs ${test_file}
    WORKING_DIRECTORY ${MODDM_SOURCE_DIR})
  set_tests_properties(pytest_${name} PROPERTIES LABELS python SKIP_RETURN_CODE 77
    ENVIRONMENT "MODDM_BUILD_DIR=${CMAKE_BINARY_DIR};PYTHONPATH=${MODDM_SOURCE_DIR}/addon")
endforeach()
