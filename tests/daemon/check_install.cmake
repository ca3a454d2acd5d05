# `cmake --install` of daemon/ into a scratch DESTDIR with prefix /usr: the binary, the unit
# (naming the installed binary and config), the udev rule and the example config land where
# systemd, udev and the unit expect them.
file(REMOVE_RECURSE "${OUT}")
execute_process(COMMAND ${CMAKE_COMMAND} -E env DESTDIR=${OUT}
                        ${CMAKE_COMMAND} -DCMAKE_INSTALL_PREFIX=/usr -P ${BUILD}/daemon/cmake_install.cmake
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "install failed (${rc}):\n${out}${err}")
endif()
foreach(f usr/bin/magcald usr/lib/systemd/system/magcald.service
          usr/lib/systemd/system/magcald@.service usr/lib/modules-load.d/magcal-serial.conf
          usr/lib/udev/rules.d/99-magcal.rules etc/magcal/magcald.conf
          usr/share/doc/magcal/README.md)
  if(NOT EXISTS "${OUT}/${f}")
    message(FATAL_ERROR "not installed: /${f}\n${out}")
  endif()
endforeach()
file(READ "${OUT}/usr/lib/systemd/system/magcald.service" unit)
if(NOT unit MATCHES "\nExecStart=/usr/bin/magcald --config /etc/magcal/magcald.conf\n")
  message(FATAL_ERROR "the installed unit does not start the installed binary with its config")
endif()
# Every file:// document the unit names is installed.
string(REGEX MATCHALL "file://[^ \n]+" docs "${unit}")
if(NOT docs)
  message(FATAL_ERROR "the installed unit names no file:// documentation")
endif()
foreach(doc IN LISTS docs)
  string(REPLACE "file://" "" doc "${doc}")
  if(NOT EXISTS "${OUT}${doc}")
    message(FATAL_ERROR "the unit's Documentation= names ${doc}, which is not installed")
  endif()
endforeach()
file(REMOVE_RECURSE "${OUT}")
