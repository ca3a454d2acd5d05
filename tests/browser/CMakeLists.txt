# Headless-Chromium test of the page magcald serves (web/static), against the real daemon on
# its simulator. Needs Debian's chromium, node and npm (scripts/install-deps.sh installs them
# with MAGCAL_WITH_BROWSER=1); playwright-core comes from npm via the committed lock file.
# Screenshots land in <build>/tests/browser/artifacts/.
add_test(NAME browser_page
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run.sh $<TARGET_FILE:magcald> $<TARGET_FILE:magcal-sim>
                 ${CMAKE_CURRENT_BINARY_DIR})
# A browser cannot run under ASan, and the test takes ~5-7 min on a loaded machine (fourteen
# daemons, a restart, waits for a live fit to pass, a 2 s bridge timeout, bridges frozen then
# killed).
set_tests_properties(browser_page PROPERTIES LABELS "no_sanitizer;slow" TIMEOUT 660)
# Not in the arm64 subset: the page's refresh timing against an emulated daemon says nothing about
# arm64, and the page and Chromium are the same on every architecture.

# Where Node or Chromium is missing the page test fails, naming them and what installs them.
add_test(NAME browser_page_names_what_it_lacks
         COMMAND env PATH=/nonexistent /bin/bash ${CMAKE_CURRENT_SOURCE_DIR}/run.sh
                 $<TARGET_FILE:magcald> $<TARGET_FILE:magcal-sim> ${CMAKE_CURRENT_BINARY_DIR}/lacks)
set_tests_properties(browser_page_names_what_it_lacks PROPERTIES
  PASS_REGULAR_EXPRESSION "browser_page needs node: Debian's nodejs, npm and chromium, which scripts/install-deps.sh installs")
