# magcald: serial acquisition (Boost.Asio, used only here), sessions, persistence and the
# Service that web/'s HttpServer serves. The code is in a static library so tests can link it.
find_package(Boost 1.74 REQUIRED)

add_library(magcald_core STATIC
  src/options.cpp
  src/log.cpp
  src/sd_notify.cpp
  src/serial_port.cpp
  src/storage.cpp
  src/samples_reader.cpp
  src/utc_time.cpp
  src/sample_chunks.cpp
  src/session.cpp
  src/session_store.cpp
  src/session_files.cpp
  src/state_dir.cpp
  src/state_dir_guard.cpp
  src/device_reader.cpp
  src/sim_bridge.cpp
  src/daemon_service.cpp
  src/device_routes.cpp
  src/results_route.cpp
  src/fit_inputs.cpp
  src/counts_gain.cpp
  src/device_identity.cpp
  src/result_hook.cpp
  src/live_fit.cpp)
target_include_directories(magcald_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(magcald_core
  PRIVATE magcal_cli magcal_input
  PUBLIC magcal_web magcal_protocol magcal_sim magcal_fit magcal_report
         Boost::boost nlohmann_json::nlohmann_json Eigen3::Eigen Threads::Threads util
  PRIVATE magcal_warnings)
target_link_libraries(magcald_core PUBLIC magcal_version)
target_compile_definitions(magcald_core PUBLIC BOOST_ASIO_NO_DEPRECATED)
# --help names magcald.md where this build installs it (the install rules below).
set_property(SOURCE src/options.cpp APPEND PROPERTY COMPILE_DEFINITIONS
  MAGCAL_DOC_DIR="${CMAKE_INSTALL_FULL_DOCDIR}")

# The unit names man:magcald(1) only where a man page is installed with it: debian/rules makes
# the pages (help2man) and sets this; `cmake --install` installs none.
option(MAGCAL_UNIT_MAN_PAGE "the installed unit's Documentation= names man:magcald(1)" OFF)

# Asio 1.18's scheduler trips g++ 12's -Wnull-dereference once inlined at -O2 (a middle-end
# warning, so the system-header exemption does not catch it); only the files using Asio opt out.
set(MAGCAL_ASIO_FILE_OPTIONS -Wno-null-dereference)
if(MAGCAL_TSAN)
  # Asio's fenced blocks use atomic_thread_fence, which g++ 12 warns TSan does not model
  # (-Wtsan): kept as a warning, since the daemon runs Asio on its one I/O thread.
  list(APPEND MAGCAL_ASIO_FILE_OPTIONS -Wno-error=tsan)
endif()
set_source_files_properties(src/device_reader.cpp src/sim_bridge.cpp src/main.cpp
  PROPERTIES COMPILE_OPTIONS "${MAGCAL_ASIO_FILE_OPTIONS}")

add_executable(magcald src/main.cpp)
target_link_libraries(magcald PRIVATE magcald_core magcal_input magcal_warnings)

install(TARGETS magcald RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# The unit, the udev rule and the example config. The unit is written at install time so it names
# the installed binary, config and documents for the install prefix (/usr -> /usr/bin/magcald,
# /etc/magcal/magcald.conf, /usr/share/doc/magcal; /usr/local -> /usr/local/bin, /usr/local/etc,
# /usr/local/share/doc/magcal).
set(MAGCAL_UNIT_SOURCE "${PROJECT_SOURCE_DIR}/systemd/magcald.service")
set(MAGCAL_CONF_SOURCE "${PROJECT_SOURCE_DIR}/systemd/magcald.conf")
set(_magcal_install_code [[
  if(CMAKE_INSTALL_PREFIX STREQUAL "/usr")
    set(_magcal_etc "/etc")
  else()
    set(_magcal_etc "${CMAKE_INSTALL_PREFIX}/etc")
  endif()
  # magcald --help names the doc directory of the prefix it was configured with.
  if(NOT CMAKE_INSTALL_PREFIX STREQUAL "@CMAKE_INSTALL_PREFIX@")
    message(WARNING "installing into ${CMAKE_INSTALL_PREFIX}, but magcald was configured for "
      "@CMAKE_INSTALL_PREFIX@ and its --help names @CMAKE_INSTALL_FULL_DOCDIR@: configure with "
      "-DCMAKE_INSTALL_PREFIX=${CMAKE_INSTALL_PREFIX} instead of --prefix")
  endif()
  file(READ "@MAGCAL_UNIT_SOURCE@" _unit)
  string(REPLACE "/usr/local/bin/magcald" "${CMAKE_INSTALL_PREFIX}/@CMAKE_INSTALL_BINDIR@/magcald" _unit "${_unit}")
  string(REPLACE "/etc/magcal/magcald.conf" "${_magcal_etc}/magcal/magcald.conf" _unit "${_unit}")
  string(REPLACE "file:///usr/share/doc/magcal/" "file://${CMAKE_INSTALL_PREFIX}/@CMAKE_INSTALL_DOCDIR@/"
                 _unit "${_unit}")
  set(_man_page "@MAGCAL_UNIT_MAN_PAGE@")  # a variable: a bare ON in if() is policy-dependent
  if(NOT _man_page)
    string(REPLACE "\nDocumentation=man:magcald(1)\n" "\n" _unit "${_unit}")
  endif()
  string(FIND "${_unit}" "file://${CMAKE_INSTALL_PREFIX}/@CMAKE_INSTALL_DOCDIR@/magcald.md" _doc)
  string(FIND "${_unit}" "\nDocumentation=man:" _man)
  if(_doc EQUAL -1 OR (NOT _man_page AND NOT _man EQUAL -1))
    message(FATAL_ERROR "magcald.service: its Documentation= lines are not the ones rewritten here")
  endif()
  set(_dir "$ENV{DESTDIR}${CMAKE_INSTALL_PREFIX}/lib/systemd/system")
  message(STATUS "Installing: ${_dir}/magcald.service")
  file(MAKE_DIRECTORY "${_dir}")
  file(WRITE "${_dir}/magcald.service" "${_unit}")
  # The template: same hardening, one daemon per bridge. Instance = the device's name under
  # /dev (e.g. magcal-bridge-rig3), its own config (port, ...) and state dir.
  string(REPLACE "--config ${_magcal_etc}/magcal/magcald.conf"
                 "--config ${_magcal_etc}/magcal/%i.conf --device /dev/%i --state-dir /var/lib/magcal-%i"
                 _template "${_unit}")
  string(REPLACE "\nStateDirectory=magcal\n" "\nStateDirectory=magcal-%i\n" _template "${_template}")
  string(REPLACE "\nDescription=magcal magnetometer calibration daemon\n"
                 "\nDescription=magcal magnetometer calibration daemon on /dev/%i\n" _template "${_template}")
  if(_template STREQUAL _unit OR NOT _template MATCHES "%i.conf" OR NOT _template MATCHES "StateDirectory=magcal-%i")
    message(FATAL_ERROR "magcald@.service: magcald.service no longer has the lines it is made from")
  endif()
  message(STATUS "Installing: ${_dir}/magcald@.service")
  file(WRITE "${_dir}/magcald@.service" "${_template}")
  # The config is the administrator's once installed: an edited one is kept, and this version
  # goes beside it as magcald.conf.new to compare with (as dpkg's .dpkg-dist).
  set(_conf "$ENV{DESTDIR}${_magcal_etc}/magcal/magcald.conf")
  if(NOT EXISTS "${_conf}")
    file(INSTALL "@MAGCAL_CONF_SOURCE@" DESTINATION "${_magcal_etc}/magcal")  # adds DESTDIR
  else()
    file(SHA256 "${_conf}" _installed)
    file(SHA256 "@MAGCAL_CONF_SOURCE@" _shipped)
    if(_installed STREQUAL _shipped)
      message(STATUS "Up-to-date: ${_conf}")
    else()
      message(STATUS "Keeping: ${_conf} (edited; this version is ${_conf}.new)")
      file(INSTALL "@MAGCAL_CONF_SOURCE@" DESTINATION "${_magcal_etc}/magcal"
           RENAME magcald.conf.new)
    endif()
  endif()
]])
string(CONFIGURE "${_magcal_install_code}" _magcal_install_code @ONLY)
install(CODE "${_magcal_install_code}")
install(FILES "${PROJECT_SOURCE_DIR}/systemd/99-magcal.rules" DESTINATION lib/udev/rules.d)
# The unit's Documentation= names both there, and --help names magcald.md (daemon/README.md).
install(FILES "${PROJECT_SOURCE_DIR}/README.md" DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(FILES README.md DESTINATION ${CMAKE_INSTALL_DOCDIR} RENAME magcald.md)
# What those two link to, at the links' paths; README.md's link to daemon/README.md is magcald.md.
file(STRINGS shipped-docs.txt _magcal_docs REGEX "^[^#]")
foreach(_doc IN LISTS _magcal_docs)
  get_filename_component(_dir "${_doc}" DIRECTORY)
  install(FILES "${PROJECT_SOURCE_DIR}/${_doc}" DESTINATION "${CMAKE_INSTALL_DOCDIR}/${_dir}")
endforeach()
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS shipped-docs.txt)
set(_magcal_doc_link [[
  set(_dir "$ENV{DESTDIR}${CMAKE_INSTALL_PREFIX}/@CMAKE_INSTALL_DOCDIR@/daemon")
  message(STATUS "Installing: ${_dir}/README.md -> ../magcald.md")
  file(MAKE_DIRECTORY "${_dir}")
  file(CREATE_LINK ../magcald.md "${_dir}/README.md" SYMBOLIC)
]])
string(CONFIGURE "${_magcal_doc_link}" _magcal_doc_link @ONLY)
install(CODE "${_magcal_doc_link}")
install(FILES "${PROJECT_SOURCE_DIR}/systemd/magcal-serial.conf" DESTINATION lib/modules-load.d)
