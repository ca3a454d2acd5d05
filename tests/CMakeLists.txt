# Each area keeps its tests in its own folder (tests/<area>/CMakeLists.txt).
# Test data copied from shared/ lives in testdata/ with its LICENSE and SOURCE notes.
set(MAGCAL_TESTDATA_DIR "${PROJECT_SOURCE_DIR}/testdata")
# Line tables only (after the build type's -g, so it wins): enough for a failing test's backtrace
# and a sanitizer's report, and full debug info makes a test file cost ~1.6x the compile CPU
# (tests/daemon/e2e_test.cpp: 18.8 s with -g, 11.4 s with -g1). The programs under test keep
# the build's own flags.
add_compile_options(-g1)
include(GoogleTest)
file(GLOB _areas LIST_DIRECTORIES true RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}/*")
list(SORT _areas)
foreach(area IN LISTS _areas)
  if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/${area}/CMakeLists.txt")
    add_subdirectory(${area})
  endif()
endforeach()
