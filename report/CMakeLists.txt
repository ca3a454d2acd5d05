# Result JSON and firmware/autopilot exports (no device or network I/O).
add_library(magcal_report STATIC
  src/result_json.cpp
  src/exports.cpp
  src/acceptance.cpp
  src/verification_json.cpp
  src/start_request.cpp
  src/fit_request.cpp)
target_include_directories(magcal_report PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(magcal_report
  PUBLIC magcal_fit magcal_units nlohmann_json::nlohmann_json
  PRIVATE magcal_warnings)
# magcal_cli: the option values' trim, shared with magcald's config parser.
target_link_libraries(magcal_report PRIVATE magcal_version magcal_cli)
