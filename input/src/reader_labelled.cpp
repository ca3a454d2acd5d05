// Lines with axis labels ("X: 12  Y: -5  Z: 300", "Mag: 1, 2, 3"), read by magcald's ascii
// decoder's own line parser: the capture's record tag, torn first lines, serial glitches and a
// second sensor's lines.
#include <algorithm>
#include <string>

#include "line_forms.hpp"
#include "magcal/protocol/decoder.hpp"
#include "sample_reader.hpp"

namespace magcal::input::detail {

namespace {

// Labelled lines of another tag than the capture's. A few among thousands ("Acc: 1, 2, 3" once
// among 5000 "Mag:" lines) are a serial glitch: bad lines, skipped with skip_bad. A sketch
// printing two sensors prints both at steady rates, the slower rarely at a hundredth of the
// faster's: a second tag on more than 1 line in kLinesPerGlitch is two sensors, whose samples
// one fit would mix, refused even with skip_bad.
constexpr std::size_t kLinesPerGlitch = 100;

}  // namespace

bool SampleFileReader::take_labelled_line(std::string_view trimmed, std::size_t line_number) {
  if (!may_be_labelled(trimmed)) return false;
  const auto xyz = protocol::parse_ascii_line(trimmed);
  if (!xyz) return false;
  take_labelled(*xyz, record_tag(trimmed).value_or(""), line_number);
  return true;
}

void SampleFileReader::take_labelled(const std::array<double, 3>& xyz, std::string_view tag,
                                     std::size_t line_number) {
  // The columns would be ignored: an error even with skip_bad, as an unknown column is.
  if (!options_.columns.empty()) {
    throw SampleFileError(line_number,
                          "line " + std::to_string(line_number) +
                              " names its axes with labels, as every line of its form does: "
                              "--columns chooses fields of unlabelled lines; leave it out");
  }
  state_ = ReaderState::expecting_data;
  if (first_labelled_line_ == 0) {
    first_labelled_line_ = line_number;
    samples_before_labelled_ = file_.samples.size() + file_.sample_count + chunk_.size();
  }
  TagCount& count = labelled_tags_[std::string(tag)];
  if (count.lines++ == 0) count.first_line = line_number;
  const Eigen::Vector3d sample(xyz[0], xyz[1], xyz[2]);
  if (main_tag_) {
    if (tag == *main_tag_) {
      keep_labelled(sample);
    } else {
      skip_stray_line();
    }
    return;
  }
  pending_.push_back({sample, std::string(tag), line_number});
  if (count.lines == 2) settle_main_tag(std::string(tag));
}

void SampleFileReader::settle_main_tag(const std::optional<std::string>& tag) {
  main_tag_ = tag;
  for (const PendingLabelled& held : pending_) {
    if (!tag || held.tag == *tag || (held.line == first_labelled_line_ && first_may_be_torn())) {
      keep_labelled(held.sample);
    } else {
      skip_stray_line();
    }
  }
  pending_.clear();
}

void SampleFileReader::keep_labelled(const Eigen::Vector3d& sample) {
  ++file_.labelled_samples;
  keep(sample);
}

void SampleFileReader::skip_stray_line() {
  if (options_.skip_bad) ++file_.skipped_lines;
}

bool SampleFileReader::first_may_be_torn() const {
  return samples_before_labelled_ == 0 && !file_.header;
}

void SampleFileReader::check_labelled_forms() {
  if (file_.labelled_samples == 0) return;
  const std::size_t others = file_.sample_count - file_.labelled_samples;
  const std::string labelled = std::to_string(file_.labelled_samples) +
                               " lines with axis labels (from line " +
                               std::to_string(first_labelled_line_) + ")";
  if (others > 1)
    throw SampleFileError(0, "the file mixes " + labelled + " with " + std::to_string(others) +
                                 " data lines of another form: one fit reads one form");
  // Torn only as the file's first line: a header before it makes it a line of another form.
  const bool first_line_is_data = !file_.header.has_value();
  if (others == 1 && (samples_before_labelled_ != 1 || !first_line_is_data))
    throw SampleFileError(0, "the file mixes " + labelled +
                                 " with a data line of another form: one fit reads one form");
  if (others == 1)
    file_.warnings.push_back("one data line without labels among " + labelled +
                             ": taken as a torn first line");
  if (labelled_tags_.size() < 2) return;
  check_labelled_tags();
}

void SampleFileReader::check_labelled_tags() {
  const auto most = std::max_element(
      labelled_tags_.begin(), labelled_tags_.end(),
      [](const auto& a, const auto& b) { return a.second.lines < b.second.lines; });
  const auto named = [](const std::string& t) {
    return t.empty() ? std::string("no tag") : "the tag '" + t + ":'";
  };
  const auto where = [&](const std::string& tag, const TagCount& count) {
    return "line " + std::to_string(count.first_line) + " has " + named(tag) + " and " +
           std::to_string(most->second.lines) + " lines (from line " +
           std::to_string(most->second.first_line) + ") " + named(most->first);
  };
  std::size_t all_lines = 0;
  std::size_t stray = 0;
  const std::pair<const std::string, TagCount>* first_stray = nullptr;
  const std::pair<const std::string, TagCount>* torn = nullptr;
  for (const auto& entry : labelled_tags_) {
    all_lines += entry.second.lines;
    if (entry.first == most->first) continue;
    if (entry.second.lines == 1 && entry.second.first_line == first_labelled_line_ &&
        first_may_be_torn()) {
      torn = &entry;
      continue;
    }
    stray += entry.second.lines;
    if (first_stray == nullptr || entry.second.first_line < first_stray->second.first_line)
      first_stray = &entry;
  }
  if (first_stray != nullptr) {
    const std::string problem = where(first_stray->first, first_stray->second);
    // The lines skipped must be the strays: the record first seen twice is the most frequent.
    if (stray * kLinesPerGlitch > all_lines || main_tag_ != most->first)
      throw SampleFileError(first_stray->second.first_line,
                            problem +
                                ": labelled lines of two records are likely two sensors; "
                                "keep one record's lines (grep)");
    const std::string count = std::to_string(stray) + (stray == 1 ? " line" : " lines");
    if (!options_.skip_bad)
      throw SampleFileError(first_stray->second.first_line,
                            problem + ": " + count +
                                " of another record among them, a serial glitch rather than a "
                                "second sensor; give --skip-bad to skip " +
                                (stray == 1 ? "it" : "them"));
    file_.warnings.push_back(problem + ": " + count + " of another record skipped as " +
                             (stray == 1 ? "a bad line" : "bad lines") + " (a serial glitch)");
  }
  if (torn != nullptr)
    file_.warnings.push_back(where(torn->first, torn->second) + ": taken as a torn first line");
}

}  // namespace magcal::input::detail
