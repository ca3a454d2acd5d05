// The Prometheus text exposition format (version 0.0.4), written one way for the daemon's
// metrics and the HTTP layer's: per metric a HELP and a TYPE line, then its samples. Names get
// the "magcal_" prefix here, so no caller spells it.
#pragma once

#include <sstream>
#include <string>
#include <string_view>

namespace magcal::web {

class PrometheusText {
 public:
  // A metric with one sample and no labels. `type` is "counter" or "gauge".
  template <class Value>
  void metric(std::string_view name, const char* type, std::string_view help, Value value) {
    family(name, type, help);
    sample(name, {}, value);
  }
  // The HELP and TYPE lines of a metric whose samples follow (sample()).
  void family(std::string_view name, const char* type, std::string_view help) {
    out_ << "# HELP magcal_" << name << ' ' << help << "\n# TYPE magcal_" << name << ' ' << type
         << '\n';
  }
  // One sample; `labels` is the text inside the braces (`code="200"`), empty for none.
  template <class Value>
  void sample(std::string_view name, std::string_view labels, Value value) {
    out_ << "magcal_" << name;
    if (!labels.empty()) out_ << '{' << labels << '}';
    out_ << ' ' << value << '\n';
  }
  std::string str() const { return out_.str(); }

 private:
  std::ostringstream out_;
};

}  // namespace magcal::web
