# The sample-file reader of the command-line tools (files, stdin, gzip), and the small-file
# reader, token-file reader and regular-file opener they share with magcald (configs, tokens,
# JSON results; its samples.csv reader opens with the opener). No device or network I/O.
# The sample-file reader is one job a file (input/README.md says which).
add_library(magcal_input STATIC
  src/sample_file.cpp src/gzip_file.cpp
  src/sample_reader.cpp src/reader_header.cpp src/reader_json.cpp src/reader_labelled.cpp
  src/text_fields.cpp src/numbers.cpp src/column_names.cpp src/line_forms.cpp
  src/sample_memory.cpp
  src/small_file.cpp src/regular_file.cpp src/token_file.cpp)
target_include_directories(magcal_input PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# zlib: gzip-compressed sample data, from a file or stdin. magcal_protocol: a labelled line
# ("X: 12  Y: -5  Z: 300") is read by the ascii decoder's own line parser, as magcald reads it.
# A program whose MAGCAL_STATIC property is set (magcal as a static PIE: programs/) takes zlib's
# archive, the others its shared library.
find_package(ZLIB REQUIRED)
find_library(MAGCAL_ZLIB_ARCHIVE NAMES libz.a)
add_library(magcal_zlib INTERFACE)
if(MAGCAL_ZLIB_ARCHIVE)
  target_link_libraries(magcal_zlib INTERFACE
    "$<IF:$<BOOL:$<TARGET_PROPERTY:MAGCAL_STATIC>>,${MAGCAL_ZLIB_ARCHIVE},ZLIB::ZLIB>")
else()
  target_link_libraries(magcal_zlib INTERFACE ZLIB::ZLIB)
endif()
target_link_libraries(magcal_input
  PUBLIC Eigen3::Eigen magcal_units
  PRIVATE nlohmann_json::nlohmann_json magcal_protocol magcal_warnings magcal_zlib)
