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

# The unit, the udev rule and the example config. The unit names the installed binary and config.
file(READ "${PROJECT_SOURCE_DIR}/systemd/magcald.service" _magcald_unit)
string(REPLACE "/usr/local/bin/magcald" "${CMAKE_INSTALL_FULL_BINDIR}/magcald" _magcald_unit "${_magcald_unit}")
string(REPLACE "/etc/magcal/magcald.conf" "${CMAKE_INSTALL_FULL_SYSCONFDIR}/magcal/magcald.conf"
       _magcald_unit "${_magcald_unit}")
file(GENERATE OUTPUT "${CMAKE_CURRENT_BINARY_DIR}/magcald.service" CONTENT "${_magcald_unit}")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${PROJECT_SOURCE_DIR}/systemd/magcald.service")
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/magcald.service" DESTINATION lib/systemd/system)
install(FILES "${PROJECT_SOURCE_DIR}/systemd/99-magcal.rules" DESTINATION lib/udev/rules.d)
install(FILES "${PROJECT_SOURCE_DIR}/systemd/magcald.conf" DESTINATION ${CMAKE_INSTALL_SYSCONFDIR}/magcal)
