# The layering rules of the top-level CMakeLists.txt, held by the sources themselves: a library
# may be linked anywhere, so only the includes show where Asio and cpp-httplib are used.
set(_check "${CMAKE_CURRENT_SOURCE_DIR}/check_includes.cmake")
add_test(NAME Boundaries.HttplibIsIncludedOnlyInWeb
  COMMAND ${CMAKE_COMMAND} -DROOT=${PROJECT_SOURCE_DIR} -DHEADER=httplib.h -DALLOWED=web
          -P ${_check})
add_test(NAME Boundaries.AsioIsIncludedOnlyInDaemon
  COMMAND ${CMAKE_COMMAND} -DROOT=${PROJECT_SOURCE_DIR} -DHEADER=boost/asio -DALLOWED=daemon
          -P ${_check})
