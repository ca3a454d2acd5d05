# The option-table parser every command-line program uses (the magcal tools, magcal-sim and
# magcald): one table per program names each option, its value, default and help, and both the
# parsing and the --help text come from it. Standard C++ only.
add_library(magcal_cli STATIC src/option_table.cpp src/daemon_rows.cpp)
target_include_directories(magcal_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(magcal_cli PRIVATE magcal_warnings)
