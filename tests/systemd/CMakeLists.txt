# magcald as a service manager drives it: on this machine (busy port, signals, reload, token
# file, exclusive tty) and booted for real in a Debian 12 container (run_container.sh, label
# systemd; needs root, debootstrap and systemd-nspawn, so it has its own CI stage).
add_executable(systemd_lifecycle_test daemon_lifecycle_test.cpp)
target_link_libraries(systemd_lifecycle_test PRIVATE magcal_test_support magcal_sim
  GTest::gtest_main magcal_warnings)
# The lifecycle tests also run under qemu-user in CI's arm64 stage (signals, TIOCEXCL, a busy
# port are the emulated kernel interface's business too); the container test does not.
gtest_discover_tests(systemd_lifecycle_test DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 120 LABELS arm64)

# Builds the .deb (dpkg-buildpackage on a copy of the tree), boots it; uncached the Debian root
# takes minutes to debootstrap, hence the timeout.
add_test(NAME systemd_container
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_container.sh ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR})
set_tests_properties(systemd_container PROPERTIES LABELS "systemd;no_sanitizer" TIMEOUT 3000
  RUN_SERIAL TRUE)
