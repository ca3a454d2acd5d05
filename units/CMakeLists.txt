# The one units vocabulary (names, spellings, conversion factors) shared by protocol/, fit/,
# report/ and the tools, and PJRC MotionCal's serial format (motioncal_format.hpp) that protocol/
# and input/ both read. Header only, standard C++ only: protocol/ and fit/ both use it and
# still do not depend on each other. enum_names.hpp, the one enum <-> string table type, lives
# here for the same reason.
add_library(magcal_units INTERFACE)
target_include_directories(magcal_units INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
