#include "samples_reader.hpp"

#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <string>
#include <string_view>
#include <utility>

#include "magcal/input/regular_file.hpp"
#include "magcal/units.hpp"

namespace magcal::daemon::storage {

namespace {

// Large enough that a read() costs little beside parsing its ~1,100 lines, small enough to be
// nothing beside the daemon's 10 MB.
constexpr std::size_t kBlockBytes = std::size_t{64} << 10;

bool parse_line(const char* begin, const char* end, Eigen::Vector3d& sample) {
  const char* cursor = begin;
  for (int axis = 0; axis < 3; ++axis) {
    double value = 0;
    const auto [next, error] = std::from_chars(cursor, end, value);
    if (error != std::errc() || !std::isfinite(value)) return false;
    sample[axis] = value;
    cursor = next;
    if (axis < 2) {
      if (cursor == end || *cursor != ',') return false;
      ++cursor;
    }
  }
  return cursor == end;
}

// "x,y,z" (older daemons) or the columns named with a unit, "x_uT,y_uT,z_uT".
bool is_samples_header(std::string_view line) {
  if (line == "x,y,z") return true;
  const auto unit_named = [&](int axis, std::string_view name) {
    const auto column = parse_axis_column(name);
    return column && column->axis == axis;
  };
  const auto first = line.find(',');
  const auto second = first == std::string_view::npos ? first : line.find(',', first + 1);
  return second != std::string_view::npos && unit_named(0, line.substr(0, first)) &&
         unit_named(1, line.substr(first + 1, second - first - 1)) &&
         unit_named(2, line.substr(second + 1));
}

// The unit a header names for all three columns ("x_uT,y_uT,z_uT"); nullopt for "x,y,z".
std::optional<Unit> unit_of_header(std::string_view line) {
  const auto first = parse_axis_column(line.substr(0, line.find(',')));
  if (!first || line != axis_columns_header(first->unit)) return std::nullopt;
  return first->unit;
}

}  // namespace

SamplesReader::SamplesReader(const std::filesystem::path& path) : path_(path) {
  // A symlink is refused, as the writes refuse one: it would serve another file as this one.
  input::OpenedFile opened = input::open_regular_file(path.string(), input::Links::refuse);
  switch (opened.status) {
    case input::OpenStatus::opened:
      fd_ = opened.fd.release();
      opened_ = opened.info;
      block_.resize(kBlockBytes);
      return;
    case input::OpenStatus::missing:
      exists_ = false;
      return;
    case input::OpenStatus::not_regular:
      not_a_file_ = true;
      break;
    case input::OpenStatus::error:
      break;
  }
  if (opened.symlink) {
    error_ = "refusing to follow the symlink " + path.string();
    return;
  }
  error_ = "cannot read " + path.string() + ": " +
           (opened.error_number != 0 ? std::strerror(opened.error_number) : "not a regular file");
}

SamplesReader::~SamplesReader() {
  if (fd_ >= 0) ::close(fd_);
}

bool SamplesReader::fill() {
  if (at_eof_ || error_) return false;
  if (begin_ > 0) {  // what is left of the block to its front, the space behind it free
    std::memmove(block_.data(), block_.data() + begin_, end_ - begin_);
    end_ -= begin_;
    begin_ = 0;
  }
  if (end_ == block_.size()) return false;  // a line longer than the block: the caller skips it
  for (;;) {
    const ssize_t got = ::read(fd_, block_.data() + end_, block_.size() - end_);
    if (got < 0 && errno == EINTR) continue;
    if (got < 0) {
      error_ = "cannot read " + path_.string() + ": " + std::strerror(errno);
      return false;
    }
    if (got == 0) {
      at_eof_ = true;
      return false;
    }
    end_ += static_cast<std::size_t>(got);
    return true;
  }
}

SamplesReader::Line SamplesReader::next(Eigen::Vector3d& sample) {
  if (fd_ < 0) return error_ ? Line::error : Line::end;
  std::size_t skipped = 0;  // bytes of a line too long for the block, already dropped
  for (;;) {
    const char* const begin = block_.data() + begin_;
    const auto* newline = static_cast<const char*>(std::memchr(begin, '\n', end_ - begin_));
    if (newline != nullptr) {
      const std::size_t length = static_cast<std::size_t>(newline - begin);
      begin_ += length + 1;
      line_begin_ = complete_bytes_;
      complete_bytes_ += skipped + length + 1;
      const bool first = std::exchange(first_line_, false);
      if (skipped > 0) return Line::bad;
      if (first && is_samples_header(std::string_view(begin, length))) {
        header_unit_ = unit_of_header(std::string_view(begin, length));
        return Line::header;
      }
      return parse_line(begin, newline, sample) ? Line::sample : Line::bad;
    }
    if (!fill()) {
      if (error_) return Line::error;
      if (!at_eof_) {  // the block is full of one line: no sample is that long
        skipped += end_;
        begin_ = end_ = 0;
        continue;
      }
      if (skipped > 0 || begin_ < end_) {
        begin_ = end_;
        return Line::torn;
      }
      return Line::end;
    }
  }
}

bool SamplesReader::rewind() {
  if (fd_ < 0) return false;
  if (::lseek(fd_, 0, SEEK_SET) != 0) {
    error_ = "cannot read " + path_.string() + ": " + std::strerror(errno);
    return false;
  }
  begin_ = end_ = 0;
  at_eof_ = false;
  first_line_ = true;
  complete_bytes_ = 0;
  line_begin_ = 0;
  return true;
}

bool SamplesReader::read_at(std::size_t offset, std::size_t size, std::string& out) {
  if (fd_ < 0) return false;
  const std::size_t start = out.size();
  out.resize(start + size);
  std::size_t done = 0;
  while (done < size) {
    const ssize_t got =
        ::pread(fd_, out.data() + start + done, size - done, static_cast<off_t>(offset + done));
    if (got < 0 && errno == EINTR) continue;
    if (got < 0) error_ = "cannot read " + path_.string() + ": " + std::strerror(errno);
    if (got <= 0) break;
    done += static_cast<std::size_t>(got);
  }
  out.resize(start + done);
  return done == size;
}

std::optional<std::string> SamplesReader::changed() const {
  if (fd_ < 0) return std::nullopt;
  struct stat now {};
  if (::fstat(fd_, &now) != 0) return "cannot read " + path_.string() + ": " + std::strerror(errno);
  const auto same_time = [](const timespec& a, const timespec& b) {
    return a.tv_sec == b.tv_sec && a.tv_nsec == b.tv_nsec;
  };
  if (now.st_size != opened_.st_size)
    return path_.string() + " changed while it was sent: " + std::to_string(opened_.st_size) +
           " bytes when opened, " + std::to_string(now.st_size) + " now";
  if (!same_time(now.st_mtim, opened_.st_mtim) || !same_time(now.st_ctim, opened_.st_ctim))
    return path_.string() +
           " changed while it was sent: written to (or its mode changed) since it " +
           "was opened, at the same length";
  return std::nullopt;
}

}  // namespace magcal::daemon::storage
