# Each area keeps its tests in its own folder (tests/<area>/CMakeLists.txt).
# Test data copied from shared/ lives in testdata/ with its LICENSE and SOURCE notes.
set(MAGCAL_TESTDATA_DIR "${PROJECT_SOURCE_DIR}/testdata")
include(GoogleTest)
file(GLOB _areas LIST_DIRECTORIES true RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}/*")
list(SORT _areas)
foreach(area IN LISTS _areas)
  if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/${area}/CMakeLists.txt")
    add_subdirectory(${area})
  endif()
endforeach()
