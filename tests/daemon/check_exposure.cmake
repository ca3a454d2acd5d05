# Runs `systemd-analyze security --offline=true UNIT` and fails when the overall exposure is
# above LIMIT (or cannot be read).
execute_process(COMMAND ${ANALYZE} security --offline=true ${UNIT}
  OUTPUT_VARIABLE out ERROR_VARIABLE err RESULT_VARIABLE rc)
string(REGEX MATCH "Overall exposure level for [^:]+: ([0-9]+\\.[0-9]+)" found "${out}${err}")
if(NOT found)
  message(FATAL_ERROR "no exposure figure in systemd-analyze output (rc ${rc}):\n${out}${err}")
endif()
set(exposure ${CMAKE_MATCH_1})
message(STATUS "exposure of ${UNIT}: ${exposure} (limit ${LIMIT})")
if(exposure GREATER LIMIT)
  message(FATAL_ERROR "exposure ${exposure} is above ${LIMIT}:\n${out}")
endif()
