# Every Blender test once per Blender release: blender_<version>_<test>, for the Blender binary (Debian's 3.4.1)
# and for each venv with PyPI's bpy (MODDM_BPY_PYTHONS, "version=python;...", written by scripts/python_envs.sh),
# where `python test.py` runs it as the binary's -P does (harness.py).
find_program(BLENDER_EXECUTABLE blender)
set(MODDM_BPY_PYTHONS "" CACHE STRING "version=python;... of the venvs with PyPI's bpy that run the Blender tests")

set(runners "")
if(BLENDER_EXECUTABLE)
  execute_process(COMMAND ${BLENDER_EXECUTABLE} --version OUTPUT_VARIABLE blender_version ERROR_QUIET)
  string(REGEX MATCH "Blender ([0-9]+\\.[0-9]+)" blender_version "${blender_version}")
  list(APPEND runners "${CMAKE_MATCH_1}=${BLENDER_EXECUTABLE}")
endif()
list(APPEND runners ${MODDM_BPY_PYTHONS})

file(GLOB BLENDER_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.py)
foreach(runner ${runners})
  string(REGEX MATCH "^([^=]+)=(.+)$" runner "${runner}")
  set(version ${CMAKE_MATCH_1})
  set(program ${CMAKE_MATCH_2})
  if(program STREQUAL BLENDER_EXECUTABLE)
    set(launch ${program} -b --factory-startup --python-exit-code 1 -P)
  else()
    set(launch ${program})
  endif()
  foreach(test_script ${BLENDER_TESTS})
    get_filename_component(name ${test_script} NAME_WE)
    set(test blender_${version}_${name})
    add_test(NAME ${test} COMMAND ${launch} ${test_script} WORKING_DIRECTORY ${MODDM_SOURCE_DIR})
    # A suite that skipped a test exits 77 (harness.py): ctest lists it under "did not run", not as passed.
    set_tests_properties(${test} PROPERTIES LABELS "blender;blender_${version}" SKIP_RETURN_CODE 77
      ENVIRONMENT "MODDM_BUILD_DIR=${CMAKE_BINARY_DIR};MODDM_SOURCE_DIR=${MODDM_SOURCE_DIR}")
  endforeach()
endforeach()

# The real-window tests (blender_tests/window/) run Blender with a window under Xvfb (scripts/install-deps.sh).
find_program(XVFB_RUN xvfb-run)
if(XVFB_RUN)
  file(GLOB WINDOW_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/window/test_*.py)
  foreach(test_script ${WINDOW_TESTS})
    get_filename_component(name ${test_script} NAME_WE)
    add_test(NAME blender_window_${name}
      COMMAND ${XVFB_RUN} -a -s "-screen 0 1280x800x24" ${BLENDER_EXECUTABLE} --factory-startup -noaudio
              --python-exit-code 1 -P ${test_script}
      WORKING_DIRECTORY ${MODDM_SOURCE_DIR})
    set_tests_properties(blender_window_${name} PROPERTIES LABELS blender TIMEOUT 300
      ENVIRONMENT "MODDM_BUILD_DIR=${CMAKE_BINARY_DIR};MODDM_SOURCE_DIR=${MODDM_SOURCE_DIR}")
  endforeach()
endif()
