file(GLOB SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
pybind11_add_module(_moddm ${SOURCES})
target_link_libraries(_moddm PRIVATE moddm_eval)
# The add-on and pytest import the module from addon/moddm, where the build places it.
set_target_properties(_moddm PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${MODDM_SOURCE_DIR}/addon/moddm)
