# `magcal` must not load cpp-httplib or what Debian's build of it brings (OpenSSL, brotli): their
# loading cost every `magcal fit` ~10 ms of CPU (fit/README.md, "Speed"). magcal-client, which
# `magcal run` executes, is the one tool that links them. Reads the ELF's DT_NEEDED entries.
execute_process(COMMAND readelf -d "${BIN}" RESULT_VARIABLE rc OUTPUT_VARIABLE dynamic
                ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "readelf -d ${BIN} failed (${rc}): ${err}")
endif()
if(NOT dynamic MATCHES "NEEDED")
  message(FATAL_ERROR "readelf -d ${BIN} lists no NEEDED entries:\n${dynamic}")
endif()
foreach(lib libcpp-httplib libssl libcrypto libbrotli)
  if(dynamic MATCHES "\\[${lib}")
    message(FATAL_ERROR "${BIN} needs ${lib}:\n${dynamic}")
  endif()
endforeach()
