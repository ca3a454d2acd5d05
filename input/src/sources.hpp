// The path reader's descriptor, opened and fstat'ed with errors that name the path. Internal to
// input/.
#pragma once

#include <string>

#include <sys/stat.h>

#include "magcal/input/sample_file.hpp"

namespace magcal::input::detail {

// The descriptor of `path`, opened to read; SampleFileError (line 0) naming it and errno if not.
int open_or_throw(const std::string& path);

// The descriptor's fstat, for the reserve and for the identity of what was read.
struct stat stat_of(int fd, const std::string& path);

// What a file's fstat says of its identity.
FileIdentity identity_of(const struct stat& info);

}  // namespace magcal::input::detail
