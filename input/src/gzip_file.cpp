// gzip-compressed sample files (a name ending in ".gz"), read through zlib into the reader's
// one buffer as a plain file is read.
#include <cerrno>
#include <cstring>
#include <memory>
#include <string>
#include <string_view>

#include <unistd.h>
#include <zlib.h>

#include "line_stream.hpp"
#include "sample_reader.hpp"
#include "sources.hpp"

namespace magcal::input::detail {

SampleScan read_gzip(const std::string& path, const SampleFileOptions& options,
                     const SampleChunkSink* sink) {
  // Opened here rather than by gzopen, for the descriptor's fstat.
  const int fd = open_or_throw(path);
  const std::unique_ptr<gzFile_s, int (*)(gzFile)> file(gzdopen(fd, "rb"), &gzclose);
  if (!file) {
    ::close(fd);
    throw SampleFileError(0, "cannot open '" + path + "': out of memory for gzip");
  }
  const struct stat info = stat_of(fd, path);
  gzbuffer(file.get(), 1 << 17);
  SampleFileReader reader(options, sink);
  LineStream lines(reader);
  lines.run([&](char* into, std::size_t room) {
    const int got = gzread(file.get(), into, static_cast<unsigned>(room));
    if (got > 0) return static_cast<std::size_t>(got);
    int code = Z_OK;
    std::string_view message = gzerror(file.get(), &code);
    // zlib's end of a cut-off stream is a 0 with Z_BUF_ERROR, not an error: without this a
    // truncated file would be fitted on its first part without a word.
    if (code == Z_BUF_ERROR) {
      throw SampleFileError(0, "'" + path + "' is cut short: its gzip data ends early");
    }
    if (got < 0) {
      // zlib names the stream "<fd:N>: " before its message (gzdopen's name for it).
      if (const auto colon = message.find(": ");
          message.starts_with("<fd:") && colon != message.npos)
        message.remove_prefix(colon + 2);
      throw SampleFileError(0, "'" + path + "' is not valid gzip data: " +
                                   (code == Z_ERRNO ? std::strerror(errno) : std::string(message)));
    }
    return static_cast<std::size_t>(got);
  });
  SampleFile samples = reader.finish();
  return {std::move(samples), identity_of(info), identity_of(stat_of(fd, path))};
}

}  // namespace magcal::input::detail
