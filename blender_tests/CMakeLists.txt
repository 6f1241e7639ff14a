find_program(BLENDER_EXECUTABLE blender)
file(GLOB BLENDER_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.py)
foreach(test_script ${BLENDER_TESTS})
  get_filename_component(name ${test_script} NAME_WE)
  add_test(NAME blender_${name}
    COMMAND ${BLENDER_EXECUTABLE} -b --factory-startup --python-exit-code 1 -P ${test_script}
    WORKING_DIRECTORY ${MODDM_SOURCE_DIR})
  # A suite that skipped a test exits 77 (harness.py): ctest lists it under "did not run", not as passed.
  set_tests_properties(blender_${name} PROPERTIES LABELS blender SKIP_RETURN_CODE 77
    ENVIRONMENT "MODDM_BUILD_DIR=${CMAKE_BINARY_DIR};MODDM_SOURCE_DIR=${MODDM_SOURCE_DIR}")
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
