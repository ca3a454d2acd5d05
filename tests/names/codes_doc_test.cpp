// What the docs list is what the code has: fit/README.md's "Refusal codes" and README.md's
// refusal paragraph name every code of fit/src/codes.cpp and report's tables, and no other;
// README.md's result table names every field of a result's JSON. A code or a field added
// without its doc line fails here.
#include <cmath>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <string>

#include <gtest/gtest.h>
#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "magcal/fit/fit.hpp"
#include "magcal/report/report.hpp"

namespace {

std::string read_doc(const char* path) {
  std::ifstream in(path);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// The `UPPER_CASE` codes from `from` up to `to` (the end of that list).
std::set<std::string> codes_between(const std::string& doc, const std::string& from,
                                    const std::string& to) {
  const std::size_t start = doc.find(from);
  EXPECT_NE(start, std::string::npos) << from;
  if (start == std::string::npos) return {};
  const std::size_t end = doc.find(to, start);
  EXPECT_NE(end, std::string::npos) << to;
  const std::string paragraph = doc.substr(start, end - start);
  std::set<std::string> codes;
  const std::regex code("`([A-Z][A-Z0-9_]+)`");
  for (std::sregex_iterator it(paragraph.begin(), paragraph.end(), code), last; it != last; ++it)
    codes.insert((*it)[1]);
  return codes;
}

// Every spelling of an enum whose to_string answers `fallback` past its last value.
template <class Enum>
std::set<std::string> spellings(const char* fallback) {
  std::set<std::string> out;
  for (int i = 0;; ++i) {
    const std::string name = magcal::fit::to_string(static_cast<Enum>(i));
    if (name == fallback) return out;
    out.insert(name);
  }
}

template <class Enum>
std::set<std::string> report_spellings(const char* fallback) {
  std::set<std::string> out;
  for (int i = 0;; ++i) {
    const std::string name = magcal::report::to_string(static_cast<Enum>(i));
    if (name == fallback) return out;
    out.insert(name);
  }
}

TEST(CodesDoc, FitReadmeListsEveryRefusalCodeOfTheFitsTable) {
  const auto table = spellings<magcal::fit::RefusalCode>("UNKNOWN");
  EXPECT_EQ(table.size(), 7u);
  EXPECT_EQ(codes_between(read_doc(MAGCAL_FIT_README), "Refusal codes (`refusal.code`", "\n2. "),
            table);
}

TEST(CodesDoc, ReadmeListsEveryRefusalCodeOfTheFitAndInputTablesAndTheFallbacks) {
  std::set<std::string> table = spellings<magcal::fit::RefusalCode>("UNKNOWN");
  for (const std::string& code : report_spellings<magcal::report::InputRefusal>("BAD_INPUT"))
    table.insert(code);
  table.insert({"BAD_INPUT", "EXPORT_REFUSED"});
  EXPECT_EQ(codes_between(read_doc(MAGCAL_README), "The refusal's `code` is one of", "\n\n"),
            table);
}

// The leaf fields of `value` as dotted paths ("calibration.K"); arrays are leaves.
void leaf_paths(const nlohmann::json& value, const std::string& path, std::set<std::string>& out) {
  if (!value.is_object()) {
    out.insert(path);
    return;
  }
  for (const auto& [key, child] : value.items())
    leaf_paths(child, path.empty() ? key : path + "." + key, out);
}

// The fields README.md's result table names in its first column: `a.b`, `.c` (a sibling of
// the name before it), `a.*` (all of a).
std::set<std::string> result_table_fields(const std::string& doc) {
  const std::size_t start = doc.find("| field | meaning |", doc.find("## The result"));
  EXPECT_NE(start, std::string::npos);
  if (start == std::string::npos) return {};
  const std::string table = doc.substr(start, doc.find("\n\n", start) - start);
  std::set<std::string> fields;
  std::istringstream rows(table);
  const std::regex name("`([a-z_.*A-Z]+)`");
  for (std::string row; std::getline(rows, row);) {
    const std::string first = row.substr(0, row.find(" | ", 2));
    std::string parent;
    for (std::sregex_iterator it(first.begin(), first.end(), name), end; it != end; ++it) {
      std::string field = (*it)[1];
      if (field.front() == '.') field = parent + field;
      const std::size_t dot = field.rfind('.');
      parent = dot == std::string::npos ? "" : field.substr(0, dot);
      fields.insert(field);
    }
  }
  return fields;
}

TEST(ResultDoc, ReadmesResultTableNamesEveryFieldOfAResult) {
  // A fit of samples on a sphere, with everything the daemon adds set.
  std::vector<Eigen::Vector3d> samples;
  for (int i = 0; i < 400; ++i) {
    const double u = -1 + 2.0 * (i + 0.5) / 400, phi = 2.39996 * i, s = std::sqrt(1 - u * u);
    samples.emplace_back(30 * s * std::cos(phi) + 3, 31 * s * std::sin(phi) - 2, 29 * u + 1);
  }
  const magcal::fit::FitOutcome outcome = magcal::fit::fit_calibration(samples, {});
  ASSERT_TRUE(outcome.ok());
  magcal::report::ResultContext context;
  context.chip = "hmc5883l";
  context.chip_source = magcal::ChipSource::device;
  context.units = magcal::Unit::counts;  // the unit a result names its gain in
  context.gain_code = 1;
  // What a fit with a prior that no longer fits adds.
  magcal::fit::FitResult result = *outcome.result;
  result.prior_remedy = magcal::fit::PriorRemedy::fit_without_prior;
  std::set<std::string> fields;
  leaf_paths(magcal::report::result_to_json(result, context), "", fields);
  const std::set<std::string> documented = result_table_fields(read_doc(MAGCAL_README));
  for (const std::string& field : fields) {
    const std::string group = field.substr(0, field.find('.')) + ".*";
    EXPECT_TRUE(documented.count(field) == 1 || documented.count(group) == 1)
        << field << " is not in README.md's result table";
  }
  for (const std::string& field : documented)
    EXPECT_TRUE(fields.count(field) == 1 || field.back() == '*') << field << " is no result field";
}

}  // namespace
