# magcal_protocol: streaming decoders for what a bridge sends. Standard C++ only, no I/O.
add_library(magcal_protocol
  src/names.cpp
  src/binary_decoder.cpp
  src/text_decoder.cpp
  src/auto_decoder.cpp
  src/command.cpp)
target_include_directories(magcal_protocol PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(magcal_protocol PUBLIC magcal_units PRIVATE magcal_warnings)
