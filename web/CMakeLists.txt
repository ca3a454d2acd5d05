# magcal_web: the HTTP layer (cpp-httplib only here). See web/include/magcal/web/service.hpp and
# web/API.md. cpp-httplib 0.11.x is a compiled library; its pkg-config cflags (OpenSSL/zlib/brotli
# support macros) must reach every file that includes httplib.h, so they come with the target.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
# src/httplib_internals.hpp reaches protected members of httplib::Server whose shape changed after
# 0.11.x; only the versions it was tested with are accepted, so an upgrade fails here, not deep
# in a compile error.
set(MAGCAL_HTTPLIB_TESTED_MIN 0.11.4)  # Debian 12
set(MAGCAL_HTTPLIB_TESTED_BELOW 0.12)
if(HTTPLIB_VERSION VERSION_LESS MAGCAL_HTTPLIB_TESTED_MIN
   OR NOT HTTPLIB_VERSION VERSION_LESS MAGCAL_HTTPLIB_TESTED_BELOW)
  message(FATAL_ERROR
    "cpp-httplib ${HTTPLIB_VERSION} found; magcal_web is tested with "
    ">= ${MAGCAL_HTTPLIB_TESTED_MIN} and < ${MAGCAL_HTTPLIB_TESTED_BELOW}. It uses httplib "
    "internals (web/src/httplib_internals.hpp): port that file, then widen this range.")
endif()

# The page: every file in web/static/ becomes a byte array in static_assets.cpp. The glob is
# re-checked at each build (CONFIGURE_DEPENDS), so a new file is picked up; an edited one re-runs
# the generator through DEPENDS.
file(GLOB MAGCAL_WEB_STATIC_FILES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/static/*")
set(MAGCAL_WEB_ASSETS_CPP "${CMAKE_CURRENT_BINARY_DIR}/static_assets.cpp")
add_custom_command(
  OUTPUT "${MAGCAL_WEB_ASSETS_CPP}"
  COMMAND "${CMAKE_COMMAND}" -DSTATIC_DIR=${CMAKE_CURRENT_SOURCE_DIR}/static
          -DOUTPUT=${MAGCAL_WEB_ASSETS_CPP} -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed_static.cmake
  DEPENDS ${MAGCAL_WEB_STATIC_FILES} "${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed_static.cmake"
  COMMENT "Embedding web/static/ into magcal_web"
  VERBATIM)

# How the API reads a JSON body, without the server: the clients check theirs the same way.
add_library(magcal_web_json STATIC src/json_text.cpp)
target_include_directories(magcal_web_json PUBLIC include)
target_link_libraries(magcal_web_json PUBLIC nlohmann_json::nlohmann_json PRIVATE magcal_warnings)

add_library(magcal_web
  src/http_server.cpp
  src/connection_server.cpp
  src/request_head.cpp
  src/auth.cpp
  "${MAGCAL_WEB_ASSETS_CPP}")
target_include_directories(magcal_web PUBLIC include PRIVATE src)
target_link_libraries(magcal_web
  PUBLIC nlohmann_json::nlohmann_json
  PRIVATE magcal_web_json PkgConfig::HTTPLIB Threads::Threads magcal_warnings)

# The client of magcald that magcal-client's `magcal run` and `magcal verify --daemon` use: here
# so that cpp-httplib stays in web/ (tests/boundaries holds it).
add_library(magcal_web_client STATIC src/daemon_client.cpp)
target_include_directories(magcal_web_client PUBLIC include)
target_link_libraries(magcal_web_client
  PUBLIC nlohmann_json::nlohmann_json
  PRIVATE PkgConfig::HTTPLIB magcal_warnings)
