# `magcal` must not load cpp-httplib or what Debian's build of it brings (OpenSSL, brotli): their
# loading cost every `magcal fit` ~10 ms of CPU (fit/README.md, "Speed"). magcal-client, which
# `magcal run` executes, is the one tool that links them. Reads the ELF's DT_NEEDED entries.
# With FIRST (a library's name), checks instead that it is the first of them: programs/
# CMakeLists.txt puts libstdc++ there so that its start-up lookups skip zlib's hash table.
execute_process(COMMAND readelf -d "${BIN}" RESULT_VARIABLE rc OUTPUT_VARIABLE dynamic
                ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "readelf -d ${BIN} failed (${rc}): ${err}")
endif()
if(NOT dynamic MATCHES "NEEDED")
  message(FATAL_ERROR "readelf -d ${BIN} lists no NEEDED entries:\n${dynamic}")
endif()
if(DEFINED FIRST)
  if(FIRST STREQUAL "")
    message(STATUS "${BIN}: no library order is kept in this build")
    return()
  endif()
  string(REGEX MATCH "\\(NEEDED\\)[^\n]*\\[([A-Za-z0-9_.+-]*)\\]" first_needed "${dynamic}")
  set(first_library "${CMAKE_MATCH_1}")
  # A prefix, not a regex: "libstdc++" holds regex operators.
  string(FIND "${first_library}" "${FIRST}." at)
  if(NOT at EQUAL 0)
    message(FATAL_ERROR "${BIN}: the first NEEDED library is ${first_library}, not ${FIRST}:\n"
                        "${dynamic}")
  endif()
  return()
endif()
foreach(lib libcpp-httplib libssl libcrypto libbrotli)
  if(dynamic MATCHES "\\[${lib}")
    message(FATAL_ERROR "${BIN} needs ${lib}:\n${dynamic}")
  endif()
endforeach()
