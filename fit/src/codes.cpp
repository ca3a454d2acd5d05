// The JSON spellings of issue and refusal codes: one table each, indexed by the enum.
#include <array>
#include <cstddef>
#include <utility>

#include "magcal/fit/fit.hpp"

namespace magcal::fit {
namespace {

constexpr std::array<std::pair<IssueCode, const char*>, 9> kIssueSpellings{{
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

constexpr std::array<std::pair<RefusalCode, const char*>, 6> kRefusalSpellings{{
    {RefusalCode::too_few_samples, "TOO_FEW_SAMPLES"},
    {RefusalCode::non_finite_input, "NON_FINITE_INPUT"},
    {RefusalCode::degenerate_geometry, "DEGENERATE_GEOMETRY"},
    {RefusalCode::not_an_ellipsoid, "NOT_AN_ELLIPSOID"},
    {RefusalCode::numerical_failure, "NUMERICAL_FAILURE"},
    {RefusalCode::invalid_option, "INVALID_OPTION"},
}};

// Each table lists its enum in declaration order, so the enum's value is the row.
template <typename Code, std::size_t N>
constexpr bool in_enum_order(const std::array<std::pair<Code, const char*>, N>& table) {
  for (std::size_t i = 0; i < N; ++i) {
    if (static_cast<std::size_t>(table[i].first) != i) return false;
  }
  return true;
}
static_assert(in_enum_order(kIssueSpellings));
static_assert(in_enum_order(kRefusalSpellings));

template <typename Code, std::size_t N>
const char* spelling(const std::array<std::pair<Code, const char*>, N>& table, Code code) {
  const auto row = static_cast<std::size_t>(code);
  return row < N ? table[row].second : "UNKNOWN";
}

}  // namespace

const char* to_string(IssueCode code) {
  return spelling(kIssueSpellings, code);
}

const char* to_string(RefusalCode code) {
  return spelling(kRefusalSpellings, code);
}

}  // namespace magcal::fit
