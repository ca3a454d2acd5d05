# What the `magcal` binary must and must not hold, read from its ELF with readelf. -DBIN=PATH,
# -DSTATIC=ON when programs/CMakeLists.txt linked it as a static PIE (its MAGCAL_STATIC
# property), and -DCHECK=one of:
#   no_http_libraries  no cpp-httplib nor what Debian's build of it brings (OpenSSL, brotli) among
#                      the DT_NEEDED entries, or linked in: their loading cost every `magcal fit`
#                      ~10 ms of CPU (fit/README.md, "Speed"); magcal-client, which `magcal run`
#                      executes, is the one tool that links them.
#   linkage            static: no interpreter, no DT_NEEDED entry, and a position-independent
#                      executable (ASLR kept). Dynamic: -DFIRST=NAME (a library's name) is the
#                      first DT_NEEDED entry, where programs/CMakeLists.txt puts libstdc++ so that
#                      its start-up lookups skip zlib's hash table; an empty FIRST: no order is
#                      kept in this build.
#   no_iostream_init   no std::ios_base::Init constructor called (among the dynamic symbols) or
#                      linked in (the symbol table): with GCC 12's libstdc++ each file that
#                      includes <iostream> constructs the standard streams and the C++ locale,
#                      ~0.4 ms and a dozen page faults of every run (programs/stdin_stream.hpp).

# readelf's ARGS output of BIN into OUT; an error when readelf fails or the output lacks MARKER,
# so that a readelf that printed nothing useful cannot pass a check that forbids something.
function(readelf_of args marker out)
  execute_process(COMMAND readelf ${args} "${BIN}" RESULT_VARIABLE rc OUTPUT_VARIABLE text
                  ERROR_VARIABLE err)
  string(REPLACE ";" " " shown "${args}")
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "readelf ${shown} ${BIN} failed (${rc}): ${err}")
  endif()
  if(NOT text MATCHES "${marker}")
    message(FATAL_ERROR "readelf ${shown} ${BIN} lists no ${marker} entries:\n${text}")
  endif()
  set(${out} "${text}" PARENT_SCOPE)
endfunction()

if(CHECK STREQUAL "no_http_libraries")
  if(STATIC)
    readelf_of("-s;-W" "Symbol table '.symtab'" symbols)
    foreach(symbol httplib SSL_CTX_new BrotliDecoderCreateInstance)
      if(symbols MATCHES "${symbol}")
        message(FATAL_ERROR "${BIN} has ${symbol} linked in")
      endif()
    endforeach()
    return()
  endif()
  readelf_of("-d" "NEEDED" dynamic)
  foreach(lib libcpp-httplib libssl libcrypto libbrotli)
    if(dynamic MATCHES "\\[${lib}")
      message(FATAL_ERROR "${BIN} needs ${lib}:\n${dynamic}")
    endif()
  endforeach()
elseif(CHECK STREQUAL "linkage")
  if(STATIC)
    readelf_of("-h;-l;-d;-W" "Type:" headers)
    if(headers MATCHES "INTERP|\\(NEEDED\\)")
      message(FATAL_ERROR "${BIN} is not static: it has an interpreter or needs a library:\n"
                          "${headers}")
    endif()
    if(NOT headers MATCHES "Type: +DYN")
      message(FATAL_ERROR "${BIN} is not position-independent (no ASLR):\n${headers}")
    endif()
    return()
  endif()
  readelf_of("-d" "NEEDED" dynamic)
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
elseif(CHECK STREQUAL "no_iostream_init")
  if(STATIC)
    readelf_of("-s;-W" "Symbol table '.symtab'" symbols)
  else()
    readelf_of("--dyn-syms;-W" "UND" symbols)
  endif()
  # std::ios_base::Init::Init(), mangled.
  if(symbols MATCHES "_ZNSt8ios_base4InitC[12]Ev")
    message(FATAL_ERROR "${BIN} constructs std::ios_base::Init: a file of it includes <iostream>")
  endif()
else()
  message(FATAL_ERROR "check_elf.cmake: CHECK is '${CHECK}', not one of no_http_libraries, "
                      "linkage, no_iostream_init")
endif()
