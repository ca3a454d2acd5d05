// JSON lines: one object per line, its keys chosen on the first object and kept.
#include <cmath>
#include <string>

#include <nlohmann/json.hpp>

#include "column_names.hpp"
#include "sample_reader.hpp"

namespace magcal::input::detail {

namespace {

// The paths to the x, y and z values: the keys --columns names (`specs`, empty without it),
// else the keys holding numbers chosen by the header's rule, else an array or {x, y, z} object
// under a magnetometer's key.
std::optional<std::array<JsonPath, 3>> choose_json_keys(const nlohmann::json& object,
                                                        const std::vector<std::string>& specs) {
  std::array<JsonPath, 3> paths;
  if (!specs.empty()) {
    // --columns names the keys; "mag.x" reaches into an object.
    for (std::size_t axis = 0; axis < 3; ++axis) {
      std::string_view spec = specs[axis];
      while (true) {
        const std::size_t dot = spec.find('.');
        paths[axis].emplace_back(spec.substr(0, dot));
        if (dot == std::string_view::npos) break;
        spec.remove_prefix(dot + 1);
      }
    }
    return paths;
  }
  std::vector<std::string> keys;  // the keys holding numbers, named as a header's names
  for (const auto& [key, value] : object.items())
    if (value.is_number()) keys.push_back(key);
  if (const auto columns = named_columns(keys)) {
    for (std::size_t axis = 0; axis < 3; ++axis) paths[axis] = {keys[(*columns)[axis]]};
    return paths;
  }
  for (const char* key : {"mag", "magnetometer", "compass", "m"}) {
    if (!object.contains(key)) continue;
    const nlohmann::json& inner = object[key];
    for (std::size_t axis = 0; axis < 3; ++axis) {
      if (inner.is_array() && inner.size() == 3) {
        paths[axis] = {key, std::string(1, static_cast<char>('0' + axis))};
      } else if (inner.is_object()) {
        paths[axis] = {key, std::string(1, "xyz"[axis])};
      } else {
        return std::nullopt;
      }
    }
    return paths;
  }
  return std::nullopt;
}

}  // namespace

void SampleFileReader::feed_json(std::string_view line, std::size_t line_number) {
  const auto bad = [&](const std::string& problem) { skip_or_throw(line_number, problem); };
  state_ = ReaderState::expecting_data;
  const nlohmann::json object = nlohmann::json::parse(line, nullptr, false);
  if (object.is_discarded() || !object.is_object()) {
    bad("not a JSON object");
    return;
  }
  if (!json_keys_) {
    json_keys_ = choose_json_keys(object, options_.columns);
    json_keys_line_ = line_number;
    if (!json_keys_) {
      // The keys are a property of the file, so a wrong guess is an error even with skip_bad.
      throw SampleFileError(line_number,
                            "line " + std::to_string(line_number) +
                                ": no magnetometer values found in the JSON object (keys like "
                                "mx, mag_x, or \"mag\": [x, y, z]); name them with --columns");
    }
  }
  Eigen::Vector3d sample;
  for (int axis = 0; axis < 3; ++axis) {
    const nlohmann::json* value = &object;
    for (const std::string& step : (*json_keys_)[static_cast<std::size_t>(axis)]) {
      if (value->is_object() && value->contains(step)) {
        value = &(*value)[step];
      } else if (value->is_array() && !step.empty() && step[0] >= '0' && step[0] <= '2' &&
                 static_cast<std::size_t>(step[0] - '0') < value->size()) {
        value = &(*value)[static_cast<std::size_t>(step[0] - '0')];
      } else {
        bad("no value for the " + std::string(1, "xyz"[axis]) + " axis");
        return;
      }
    }
    if (!value->is_number() || !std::isfinite(value->get<double>())) {
      bad("the " + std::string(1, "xyz"[axis]) + " value is not a finite number");
      return;
    }
    sample[axis] = value->get<double>();
  }
  keep(sample);
}

}  // namespace magcal::input::detail
