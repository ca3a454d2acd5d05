// What the readers of a path share: the descriptor opened and fstat'ed with errors that name the
// path, and the gzip reader (gzip_file.cpp) the path reader hands a ".gz" name to. Internal to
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

// Reads the gzip file at `path` as read_path does a plain one: the samples kept (sink null) or
// handed to the sink.
SampleScan read_gzip(const std::string& path, const SampleFileOptions& options,
                     const SampleChunkSink* sink);

}  // namespace magcal::input::detail
