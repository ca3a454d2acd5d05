# magcald: serial acquisition (Boost.Asio, used only here), sessions, persistence and the
# Service that web/'s HttpServer serves. The code is in a static library so tests can link it.
find_package(Boost 1.74 REQUIRED)

add_library(magcald_core STATIC
  src/options.cpp
  src/log.cpp
  src/sd_notify.cpp
  src/serial_port.cpp
  src/storage.cpp
  src/session_store.cpp
  src/device_reader.cpp
  src/sim_bridge.cpp
  src/daemon_service.cpp)
target_include_directories(magcald_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(magcald_core
  PUBLIC magcal_web magcal_protocol magcal_sim magcal_fit magcal_report
         Boost::boost nlohmann_json::nlohmann_json Eigen3::Eigen Threads::Threads util
  PRIVATE magcal_warnings)
target_compile_definitions(magcald_core PUBLIC MAGCAL_VERSION="${PROJECT_VERSION}"
  BOOST_ASIO_NO_DEPRECATED)

# Asio 1.18's scheduler trips g++ 12's -Wnull-dereference once inlined at -O2 (a middle-end
# warning, so the system-header exemption does not catch it); only the files using Asio opt out.
set_source_files_properties(src/device_reader.cpp src/sim_bridge.cpp src/main.cpp
  PROPERTIES COMPILE_OPTIONS "-Wno-null-dereference")

add_executable(magcald src/main.cpp)
target_link_libraries(magcald PRIVATE magcald_core magcal_warnings)

install(TARGETS magcald RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
