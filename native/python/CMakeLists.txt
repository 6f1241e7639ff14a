file(GLOB SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)

# The add-on and pytest import the module from addon/moddm. It is linked in the build tree and then renamed
# into place, so that a Blender or pytest run never sees a half-written file while another build links.
function(moddm_python_module target)
  target_link_libraries(${target} PRIVATE moddm_eval)
  set(dest ${MODDM_SOURCE_DIR}/addon/moddm/$<TARGET_FILE_NAME:${target}>)
  add_custom_command(TARGET ${target} POST_BUILD
    COMMAND ${CMAKE_COMMAND} -E copy $<TARGET_FILE:${target}> ${dest}.tmp
    COMMAND ${CMAKE_COMMAND} -E rename ${dest}.tmp ${dest}
    VERBATIM)
endfunction()

pybind11_add_module(_moddm ${SOURCES})
moddm_python_module(_moddm)

# The same module for the second CPython (top-level CMakeLists.txt), with that interpreter's extension suffix.
if(MODDM_SECOND_PYTHON)
  set(target _moddm_py${Python_VERSION_MAJOR}${Python_VERSION_MINOR})
  Python_add_library(${target} MODULE WITH_SOABI ${SOURCES})
  target_link_libraries(${target} PRIVATE pybind11::headers)
  set_target_properties(${target} PROPERTIES OUTPUT_NAME _moddm CXX_VISIBILITY_PRESET hidden
    VISIBILITY_INLINES_HIDDEN ON)
  moddm_python_module(${target})
endif()
