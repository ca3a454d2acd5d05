// The line forms read past or read otherwise before the fields are split: a logger's metadata
// pair, a sketch's banner, a serial-monitor timestamp, a record tag ("Raw:", "Uni:"), a line that
// may carry axis labels. Internal to input/.
#pragma once

#include <optional>
#include <string_view>

namespace magcal::input::detail {

// "key,value" ("key;value" in a ';' file): exactly one separator, with text on both sides.
bool is_key_value_pair(std::string_view line, char separator);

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
