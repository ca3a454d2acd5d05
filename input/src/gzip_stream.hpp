// gzip data inflated from a source's own reads (gzip_file.cpp): the line stream turns to it when
// a source's first bytes are gzip's magic, whatever the source (a file of any name, stdin, text
// in memory). Internal to input/.
#pragma once

#include <cstddef>
#include <functional>
#include <memory>
#include <string_view>

namespace magcal::input::detail {

class GzipStream {
 public:
  // `read_some(into, room)`: the source's raw bytes, 0 at the end.
  using ReadSome = std::function<std::size_t(char*, std::size_t)>;

  // `first_bytes`: what was read of the source already (its magic at least), inflated first.
  GzipStream(ReadSome source, std::string_view first_bytes);
  ~GzipStream();
  GzipStream(const GzipStream&) = delete;
  GzipStream& operator=(const GzipStream&) = delete;

  // Up to `room` inflated bytes, 0 at the end. Members one after another (gzip files joined
  // with cat) read as one. Throws SampleFileError (line 0) for data cut short or not gzip.
  std::size_t read_some(char* into, std::size_t room);

 private:
  struct State;  // zlib's stream, kept out of the header
  std::unique_ptr<State> state_;
  ReadSome source_;
};

}  // namespace magcal::input::detail
