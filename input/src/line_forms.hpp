// The line forms read past or read otherwise before the fields are split: a logger's metadata
// pair, a sketch's banner, a serial-monitor timestamp, a record tag ("Raw:", "Uni:"), a line that
// may carry axis labels. Internal to input/.
#pragma once

#include <optional>
#include <string_view>
#include <vector>

namespace magcal::input::detail {

// Metadata: a line before the first data line that is neither a sample nor a line of names
// (no numbers: the header, or a title before it), read past. The one rule for such lines: a
// sketch's banner (is_banner_line: "Max Value: 800.00 uT", "-----"), a logger's "key,value"
// pair with fewer than three numbers, its key no number ("Fs,50.00", "Initialization time,60";
// "Fs;50,00" in a ';' file), or a line of more words than numbers, a title or a note ("Magnetometer
// log, 100 Hz, 3 axes, 16 bit", "Calibration run 7", "HMC5883L rev 2"). `trimmed`: the line as the
// fields were split from; `written`: as in the file, for the pair's separator; empty fields are no
// words.
bool is_metadata_line(std::string_view trimmed, std::string_view written,
                      const std::vector<std::string_view>& fields, char separator);

// Drops an Arduino IDE serial-monitor timestamp, "12:01:02.345 -> " (its "Show timestamp").
std::string_view without_timestamp(std::string_view line);

// A serial record tag, "Raw" of "Raw:1,2,3": letters and digits from a letter, then ':' (not
// a time).
std::optional<std::string_view> record_tag(std::string_view line);

// A banner line of a sketch's setup, "Max Value: 800.00 uT", "Driver Ver: 1" (Adafruit's sensor
// sketches): a label of words (letters, digits, blanks, from a letter) closed by ':', then one
// or two numbers (a line without numbers is a header), or a rule ("-----", "=====") around
// them. No data line is either.
bool is_banner_line(std::string_view line);

// A line the ascii decoder's parser may read as a labelled sample: a tagged record other than
// MotionCal's ("X: 12  Y: -5  Z: 300", "Mag: 1, 2, 3"), or one with '=', brackets or '|' ("x=12
// y=-5 z=300", "(12, -5, 300)"), none of which a field of numbers holds. Other lines are read by
// columns as before, so no file that was read reads otherwise.
bool may_be_labelled(std::string_view line);

}  // namespace magcal::input::detail
