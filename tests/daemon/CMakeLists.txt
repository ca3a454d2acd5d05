# magcald end to end: the real binary, real ptys, real HTTP (tests/support's harness), plus unit
# tests of the config parser and the state-dir files.
# Also runs under qemu-user in CI's arm64 stage (scripts/arm64-stage.sh selects label arm64).
set_property(DIRECTORY APPEND PROPERTY LABELS arm64)
add_executable(daemon_e2e_test e2e_test.cpp)
target_link_libraries(daemon_e2e_test PRIVATE magcal_test_support magcal_sim magcal_protocol
  GTest::gtest_main magcal_warnings util)
# /metrics as written before its table of metrics; a new metric adds its lines there too.
target_compile_definitions(daemon_e2e_test PRIVATE
  MAGCAL_METRICS_GOLDEN="${CMAKE_CURRENT_SOURCE_DIR}/metrics_with_a_session.prom"
  MAGCAL_DOC_DIR="${CMAKE_INSTALL_FULL_DOCDIR}")
gtest_discover_tests(daemon_e2e_test DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 120)

add_executable(daemon_unit_test unit_test.cpp)
target_link_libraries(daemon_unit_test
  PRIVATE magcald_core magcal_test_support magcal_test_files GTest::gtest_main magcal_warnings)
target_compile_definitions(daemon_unit_test PRIVATE
  MAGCAL_DAEMON_README="${PROJECT_SOURCE_DIR}/daemon/README.md"
  MAGCAL_API_MD="${PROJECT_SOURCE_DIR}/web/API.md"
  MAGCAL_PAGE_STOP_REASONS="${PROJECT_SOURCE_DIR}/web/static/stop_reasons.js"
  MAGCAL_PAGE_ISSUE_ADVICE="${PROJECT_SOURCE_DIR}/web/static/issue_advice.js")
gtest_discover_tests(daemon_unit_test DISCOVERY_TIMEOUT 30)

# The unit's hardening, measured by systemd itself; fails above an exposure of 2.0.
find_program(SYSTEMD_ANALYZE systemd-analyze)
if(SYSTEMD_ANALYZE)
  add_test(NAME systemd_unit_exposure
    COMMAND ${CMAKE_COMMAND} -DANALYZE=${SYSTEMD_ANALYZE}
            -DUNIT=${PROJECT_SOURCE_DIR}/systemd/magcald.service -DLIMIT=2.0
            -P ${CMAKE_CURRENT_SOURCE_DIR}/check_exposure.cmake)
  set_tests_properties(systemd_unit_exposure PROPERTIES LABELS no_sanitizer)
endif()

# cmake --install lays out bin, unit, udev rule, config and documents (into a scratch DESTDIR),
# and a second install keeps an edited config.
# The installed documents' links are checked by check_doc_links.py (python3, a CI dependency).
# systemctl --root enables the template in the scratch root, as an operator would on the machine.
find_program(PYTHON3 python3 REQUIRED)
find_program(SYSTEMCTL systemctl)
add_test(NAME daemon_install_layout
  COMMAND ${CMAKE_COMMAND} -DBUILD=${PROJECT_BINARY_DIR} -DSOURCE=${PROJECT_SOURCE_DIR}
          -DOUT=${CMAKE_CURRENT_BINARY_DIR}/install-root -DPYTHON3=${PYTHON3}
          -DSYSTEMCTL=${SYSTEMCTL} -DPREFIX=${CMAKE_INSTALL_PREFIX}
          -DDOCDIR=${CMAKE_INSTALL_FULL_DOCDIR}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/check_install.cmake)

# Units from the frames and the autopilot exports' query parameters, end to end.
add_executable(daemon_units_e2e_test units_e2e_test.cpp)
target_link_libraries(daemon_units_e2e_test PRIVATE magcal_test_support magcal_sim magcal_protocol
  magcal_fit GTest::gtest_main magcal_warnings util)
# `magcal fit` on the daemon's GET /samples, in each unit.
target_compile_definitions(daemon_units_e2e_test PRIVATE MAGCAL_PATH="$<TARGET_FILE:magcal>"
  MAGCAL_SHIPPED_CONF="${PROJECT_SOURCE_DIR}/systemd/magcald.conf")
add_dependencies(daemon_units_e2e_test magcal)
gtest_discover_tests(daemon_units_e2e_test DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 120)

# `magcal decode` on a live tty (a pty the test writes frames to), stopped by a signal.
add_executable(daemon_decode_tty_test decode_tty_test.cpp)
target_link_libraries(daemon_decode_tty_test PRIVATE magcal_test_support magcal_protocol
  GTest::gtest_main magcal_warnings util)
target_compile_definitions(daemon_decode_tty_test PRIVATE MAGCAL_PATH="$<TARGET_FILE:magcal>")
add_dependencies(daemon_decode_tty_test magcal)
gtest_discover_tests(daemon_decode_tty_test DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 120)

# One coverage definition: /status, the live fit, the result and the history agree.
add_executable(daemon_coverage_e2e_test coverage_e2e_test.cpp)
target_link_libraries(daemon_coverage_e2e_test PRIVATE magcal_test_support magcal_sim
  magcal_protocol GTest::gtest_main magcal_warnings util)
gtest_discover_tests(daemon_coverage_e2e_test DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 120)

# A session's rate_hz after an unplug and after a crash, end to end.
add_executable(daemon_rate_e2e_test rate_e2e_test.cpp)
target_link_libraries(daemon_rate_e2e_test PRIVATE magcal_test_support magcal_sim
  magcal_protocol GTest::gtest_main magcal_warnings util)
gtest_discover_tests(daemon_rate_e2e_test DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 120)

# The bridge's commands end to end: /device, /device/config, /selftest against the simulator
# (--device sim) and against a test playing a bridge on a pty.
add_executable(daemon_device_e2e_test device_e2e_test.cpp)
target_link_libraries(daemon_device_e2e_test PRIVATE magcal_test_support magcal_test_files magcal_sim
  magcal_protocol GTest::gtest_main magcal_warnings util)
target_compile_definitions(daemon_device_e2e_test PRIVATE
  MAGCAL_SIM_PATH="$<TARGET_FILE:magcal-sim>")
add_dependencies(daemon_device_e2e_test magcald magcal-sim)
gtest_discover_tests(daemon_device_e2e_test DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 120)
# web/API.md against the real daemon's /status, session object and /metrics.
add_executable(daemon_api_doc_test api_doc_test.cpp)
target_link_libraries(daemon_api_doc_test PRIVATE magcal_test_support GTest::gtest_main
  magcal_warnings)
target_compile_definitions(daemon_api_doc_test PRIVATE
  MAGCAL_API_MD="${PROJECT_SOURCE_DIR}/web/API.md")
gtest_discover_tests(daemon_api_doc_test DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 120)
# GET /samples?from=N: the rows from an index on, the session and next index in headers.
add_executable(daemon_samples_e2e_test samples_e2e_test.cpp)
target_link_libraries(daemon_samples_e2e_test PRIVATE magcal_test_support magcal_sim
  GTest::gtest_main magcal_warnings)
gtest_discover_tests(daemon_samples_e2e_test DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 120)
