file(GLOB SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
pybind11_add_module(_moddm ${SOURCES})
target_link_libraries(_moddm PRIVATE moddm_eval)
# The add-on and pytest import the module from addon/moddm. It is linked in the build tree and then renamed
# into place, so that a Blender or pytest run never sees a half-written file while another build links.
set(MODDM_MODULE_DEST ${MODDM_SOURCE_DIR}/addon/moddm/$<TARGET_FILE_NAME:_moddm>)
add_custom_command(TARGET _moddm POST_BUILD
  COMMAND ${CMAKE_COMMAND} -E copy $<TARGET_FILE:_moddm> ${MODDM_MODULE_DEST}.tmp
  COMMAND ${CMAKE_COMMAND} -E rename ${MODDM_MODULE_DEST}.tmp ${MODDM_MODULE_DEST}
  VERBATIM)
