file(GLOB SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(moddm_text STATIC ${SOURCES})
target_include_directories(moddm_text PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
find_package(ICU REQUIRED COMPONENTS uc)  # Unicode tables of the BERT word-piece tokenizer
target_link_libraries(moddm_text PUBLIC nlohmann_json::nlohmann_json PRIVATE ICU::uc)
target_compile_definitions(moddm_text PUBLIC MODDM_DATA_DIR="${MODDM_DATA_DIR}")
target_compile_options(moddm_text PRIVATE -Wall -Wextra)
