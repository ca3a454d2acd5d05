// The JSON spellings of issue, prior-remedy and refusal codes: one table each, indexed by the
// enum; the refusals' table also says which of them a new rotation can change.
#include <array>
#include <cstddef>
#include <optional>
#include <string>

#include "magcal/fit/fit.hpp"

namespace magcal::fit {
namespace {

struct IssueRow {
  IssueCode code;
  const char* spelling;
};
constexpr std::array<IssueRow, 9> kIssueSpellings{{
    {IssueCode::low_coverage, "LOW_COVERAGE"},
    {IssueCode::near_planar, "NEAR_PLANAR"},
    {IssueCode::high_residual, "HIGH_RESIDUAL"},
    {IssueCode::weak_determination, "WEAK_DETERMINATION"},
    {IssueCode::many_outliers, "MANY_OUTLIERS"},
    {IssueCode::ill_conditioned, "ILL_CONDITIONED"},
    {IssueCode::field_out_of_range, "FIELD_OUT_OF_RANGE"},
    {IssueCode::model_reduced, "MODEL_REDUCED"},
    {IssueCode::prior_mismatch, "PRIOR_MISMATCH"},
}};

struct PriorRemedyRow {
  PriorRemedy code;
  const char* spelling;
};
constexpr std::array<PriorRemedyRow, 3> kPriorRemedySpellings{{
    {PriorRemedy::fit_without_prior, "fit_without_prior"},
    {PriorRemedy::full_rotation, "full_rotation"},
    {PriorRemedy::give_units, "give_units"},
}};

// Every refusal: its spelling and whether a new rotation of the unit can change it. A bad
// option (the target field, a prior's K) refuses every rotation alike; the rest judge the samples.
struct RefusalRow {
  RefusalCode code;
  const char* spelling;
  bool depends_on_samples;
};
constexpr std::array<RefusalRow, 7> kRefusalSpellings{{
    {RefusalCode::too_few_samples, "TOO_FEW_SAMPLES", true},
    {RefusalCode::non_finite_input, "NON_FINITE_INPUT", true},
    {RefusalCode::degenerate_geometry, "DEGENERATE_GEOMETRY", true},
    {RefusalCode::not_an_ellipsoid, "NOT_AN_ELLIPSOID", true},
    {RefusalCode::numerical_failure, "NUMERICAL_FAILURE", true},
    {RefusalCode::invalid_option, "INVALID_OPTION", false},
    {RefusalCode::outliers_dominate, "OUTLIERS_DOMINATE", true},
}};

// Each table lists its enum in declaration order, so the enum's value is the row.
template <typename Row, std::size_t N>
constexpr bool in_enum_order(const std::array<Row, N>& table) {
  for (std::size_t i = 0; i < N; ++i) {
    if (static_cast<std::size_t>(table[i].code) != i) return false;
  }
  return true;
}
static_assert(in_enum_order(kIssueSpellings));
static_assert(in_enum_order(kRefusalSpellings));
static_assert(in_enum_order(kPriorRemedySpellings));

template <typename Row, std::size_t N, typename Code>
const char* spelling(const std::array<Row, N>& table, Code code) {
  const auto row = static_cast<std::size_t>(code);
  return row < N ? table[row].spelling : "UNKNOWN";
}

}  // namespace

const char* to_string(IssueCode code) {
  return spelling(kIssueSpellings, code);
}

const char* to_string(PriorRemedy remedy) {
  return spelling(kPriorRemedySpellings, remedy);
}

const char* to_string(RefusalCode code) {
  return spelling(kRefusalSpellings, code);
}

std::optional<RefusalCode> parse_refusal_code(const std::string& text) {
  for (const RefusalRow& row : kRefusalSpellings)
    if (text == row.spelling) return row.code;
  return std::nullopt;
}

bool depends_on_samples(RefusalCode code) {
  const auto row = static_cast<std::size_t>(code);
  return row >= kRefusalSpellings.size() || kRefusalSpellings[row].depends_on_samples;
}

std::string refusal_names(bool depends) {
  std::string out;
  for (const RefusalRow& row : kRefusalSpellings)
    if (row.depends_on_samples == depends)
      out += (out.empty() ? "" : ", ") + std::string(row.spelling);
  return out;
}

}  // namespace magcal::fit
