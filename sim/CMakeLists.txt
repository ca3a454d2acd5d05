# magcal_sim: the bridge simulator (pure: produces bytes; magcal-sim and the daemon do the I/O).
# spec.cpp also reads a --truth JSON file when asked to.
add_library(magcal_sim src/simulator.cpp src/spec.cpp)
target_include_directories(magcal_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(magcal_sim PUBLIC magcal_protocol magcal_cli PRIVATE nlohmann_json::nlohmann_json magcal_warnings)
