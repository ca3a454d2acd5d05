# `magcal` must not construct the standard streams at start-up: with GCC 12's libstdc++ each file
# that includes <iostream> does (std::ios_base::Init, the C++ locale), ~0.4 ms and a dozen page
# faults of every run (programs/stdin_stream.hpp). Reads the ELF's dynamic symbols.
execute_process(COMMAND readelf --dyn-syms -W "${BIN}" RESULT_VARIABLE rc OUTPUT_VARIABLE symbols
                ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "readelf --dyn-syms ${BIN} failed (${rc}): ${err}")
endif()
if(NOT symbols MATCHES "UND")
  message(FATAL_ERROR "readelf --dyn-syms ${BIN} lists no undefined symbols:\n${symbols}")
endif()
# std::ios_base::Init::Init(), mangled.
if(symbols MATCHES "_ZNSt8ios_base4InitC[12]Ev")
  message(FATAL_ERROR "${BIN} constructs std::ios_base::Init: a file of it includes <iostream>")
endif()
