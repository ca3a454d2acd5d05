// gzip data, told by its magic bytes whatever the source or its name: inflated through zlib from
// the source's own reads into the reader's one buffer, as plain bytes are read.
#include "gzip_stream.hpp"

#include <algorithm>
#include <cstring>
#include <string>

#include <zlib.h>

#include "magcal/input/sample_file.hpp"

namespace magcal::input::detail {

struct GzipStream::State {
  // The first bytes may fill the line stream's whole buffer: room for them, or for one read.
  explicit State(std::size_t first_bytes)
      : in_bytes(std::max(kReadBytes, first_bytes)),
        in(std::make_unique<unsigned char[]>(in_bytes)) {}
  static constexpr std::size_t kReadBytes = std::size_t{1} << 17;
  z_stream z{};
  std::size_t in_bytes;
  std::unique_ptr<unsigned char[]> in;
  bool source_ended = false;
  bool member_ended = false;  // between members (files joined with cat), or at the end
};

GzipStream::GzipStream(ReadSome source, std::string_view first_bytes)
    : state_(std::make_unique<State>(first_bytes.size())), source_(std::move(source)) {
  z_stream& z = state_->z;
  // 16 + MAX_WBITS: a gzip header and trailer, not zlib's.
  if (inflateInit2(&z, 16 + MAX_WBITS) != Z_OK) throw SampleFileError(0, "out of memory for gzip");
  std::memcpy(state_->in.get(), first_bytes.data(), first_bytes.size());
  z.next_in = state_->in.get();
  z.avail_in = static_cast<uInt>(first_bytes.size());
}

GzipStream::~GzipStream() {
  inflateEnd(&state_->z);
}

std::size_t GzipStream::read_some(char* into, std::size_t room) {
  State& s = *state_;
  z_stream& z = s.z;
  while (true) {
    if (z.avail_in == 0 && !s.source_ended) {
      const std::size_t got = source_(reinterpret_cast<char*>(s.in.get()), s.in_bytes);
      s.source_ended = got == 0;
      z.next_in = s.in.get();
      z.avail_in = static_cast<uInt>(got);
    }
    if (s.member_ended) {
      if (z.avail_in == 0) return 0;  // the source ended after a whole member
      inflateReset(&z);               // another member follows (files joined)
      s.member_ended = false;
    }
    z.next_out = reinterpret_cast<unsigned char*>(into);
    z.avail_out = static_cast<uInt>(room);
    const int code = inflate(&z, Z_NO_FLUSH);
    const std::size_t made = room - z.avail_out;
    if (code == Z_STREAM_END) s.member_ended = true;
    if (code == Z_BUF_ERROR && s.source_ended && z.avail_in == 0) {
      // Without this a truncated file would be fitted on its first part without a word.
      throw SampleFileError(0, "the gzip data is cut short: it ends early");
    }
    if (code != Z_OK && code != Z_STREAM_END && code != Z_BUF_ERROR) {
      throw SampleFileError(
          0, std::string("not valid gzip data: ") + (z.msg != nullptr ? z.msg : zError(code)));
    }
    if (made > 0) return made;
  }
}

}  // namespace magcal::input::detail
