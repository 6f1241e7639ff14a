# One ctest entry per pytest file and Python, so that a file whose tests skip (exit 77, conftest.py) shows as
# skipped: pytest_3.11_<file> under Python3_EXECUTABLE (Debian's, NumPy 1) and pytest_3.13_<file> under
# MODDM_SECOND_PYTHON (the bpy 5.2 venv, NumPy 2), each importing the _moddm built for it.
file(GLOB PYTEST_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.py)
# What only Debian's Python has: PyTorch (the twin and sentence-encoder references) and Dask.
set(SYSTEM_PYTHON_ONLY test_twin test_dask_batch test_sentence_encoder)

function(add_pytests python version skip)
  foreach(test_file ${PYTEST_FILES})
    get_filename_component(name ${test_file} NAME_WE)
    if(name IN_LIST ${skip})
      continue()
    endif()
    add_test(NAME pytest_${version}_${name}
      COMMAND ${python} -m pytest -q -rs ${test_file}
      WORKING_DIRECTORY ${MODDM_SOURCE_DIR})
    set_tests_properties(pytest_${version}_${name} PROPERTIES LABELS "python;python_${version}" SKIP_RETURN_CODE 77
      ENVIRONMENT "MODDM_BUILD_DIR=${CMAKE_BINARY_DIR};PYTHONPATH=${MODDM_SOURCE_DIR}/addon")
  endforeach()
endfunction()

add_pytests(${Python3_EXECUTABLE} ${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR} NONE)
if(MODDM_SECOND_PYTHON)
  add_pytests(${MODDM_SECOND_PYTHON} ${Python_VERSION_MAJOR}.${Python_VERSION_MINOR} SYSTEM_PYTHON_ONLY)
endif()
