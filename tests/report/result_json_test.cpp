// The result JSON: the shape README.md documents, and never a NaN or Inf.
#include <cmath>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "magcal/report/report.hpp"
#include "magcal/report/start_request.hpp"

namespace magcal::report {
namespace {

using nlohmann::json;

// A result as the fit would make it, with the thesis's K_m and b_m (counts).
fit::FitResult thesis_like_result() {
  fit::FitResult result;
  result.model = fit::Model::full;
  result.form = fit::Form::upper;
  result.K << 4.08e-3, 2.54e-5, 5.36e-4, 0, 4.04e-3, -1.13e-4, 0, 0, 4.77e-3;
  result.b << -63.16, -209.61, -38.62;
  result.K_stddev = Eigen::Matrix3d::Constant(1e-6);
  result.b_stddev << 0.1, 0.2, 0.3;
  result.field_radius = 235.0;
  result.field_radius_stddev = 0.5;
  result.condition_number = 1.18;
  result.relative_stddev = 2e-3;
  result.jackknife_groups = 20;
  result.target_field = 1.0;
  result.verification.center << 1e-4, -2e-4, 3e-4;
  result.verification.radius = 0.996;
  result.verification.radius_std = 1.54e-2;
  result.uncalibrated.center << -60, -200, -40;
  result.uncalibrated.radius = 230;
  result.uncalibrated.radius_std = 20;
  result.noise_sigma = 3.6;
  result.coverage.regions_total = fit::kCoverageRegions;
  result.coverage.hit.assign(fit::kCoverageRegions, false);
  for (int i = 0; i < 80; ++i) result.coverage.hit[static_cast<std::size_t>(i)] = true;
  result.coverage.regions_hit = 80;
  result.coverage.fraction = 0.8;
  result.samples_total = 1000;
  result.samples_used = 990;
  result.outliers = 10;
  result.verdict = fit::Verdict::marginal;
  result.issues.push_back(
      {fit::IssueCode::low_coverage, "Only 80 % of the sphere of directions was seen."});
  return result;
}

TEST(ResultJson, HasEveryFieldOfTheDocumentedShape) {
  ResultContext context;
  context.input.skipped_lines = 4;
  context.input.overflow = 2;
  context.units = Units::counts;
  const json j = result_to_json(thesis_like_result(), context);

  EXPECT_EQ(j.at("model_equation"), "C = K (m - b)");
  EXPECT_EQ(j.at("units"), "counts");
  EXPECT_TRUE(j.at("magcal_version").is_string());

  const json& cal = j.at("calibration");
  EXPECT_EQ(cal.at("model"), "full");
  EXPECT_EQ(cal.at("form"), "upper");
  ASSERT_EQ(cal.at("K").size(), 3u);
  ASSERT_EQ(cal.at("K")[0].size(), 3u);
  EXPECT_DOUBLE_EQ(cal.at("K")[0][2].get<double>(), 5.36e-4);
  EXPECT_DOUBLE_EQ(cal.at("K")[1][2].get<double>(), -1.13e-4);
  EXPECT_DOUBLE_EQ(cal.at("K")[2][0].get<double>(), 0.0);
  EXPECT_DOUBLE_EQ(cal.at("b")[1].get<double>(), -209.61);
  EXPECT_EQ(cal.at("K_stddev").size(), 3u);
  EXPECT_DOUBLE_EQ(cal.at("b_stddev")[2].get<double>(), 0.3);
  EXPECT_DOUBLE_EQ(cal.at("field_radius").get<double>(), 235.0);
  EXPECT_DOUBLE_EQ(cal.at("target_field").get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(cal.at("field_radius_stddev").get<double>(), 0.5);
  EXPECT_EQ(cal.at("jackknife_groups"), 20);
  EXPECT_DOUBLE_EQ(j.at("quality").at("condition_number").get<double>(), 1.18);
  EXPECT_DOUBLE_EQ(j.at("quality").at("relative_stddev").get<double>(), 2e-3);

  for (const char* sphere : {"verification", "uncalibrated"}) {
    SCOPED_TRACE(sphere);
    EXPECT_EQ(j.at(sphere).at("center").size(), 3u);
    EXPECT_TRUE(j.at(sphere).at("radius").is_number());
    EXPECT_TRUE(j.at(sphere).at("radius_std").is_number());
  }
  EXPECT_DOUBLE_EQ(j.at("verification").at("radius_std").get<double>(), 1.54e-2);
  EXPECT_DOUBLE_EQ(j.at("noise").at("sigma").get<double>(), 3.6);

  const json& coverage = j.at("coverage");
  EXPECT_DOUBLE_EQ(coverage.at("fraction").get<double>(), 0.8);
  EXPECT_EQ(coverage.at("regions_total"), 100);
  EXPECT_EQ(coverage.at("regions_hit"), 80);
  const std::string hit = coverage.at("hit").get<std::string>();
  ASSERT_EQ(hit.size(), 100u);
  EXPECT_EQ(hit.substr(0, 80), std::string(80, '1'));
  EXPECT_EQ(hit.substr(80), std::string(20, '0'));

  const json& samples = j.at("samples");
  EXPECT_EQ(samples.at("total"), 1000);
  EXPECT_EQ(samples.at("used"), 990);
  EXPECT_EQ(samples.at("outliers"), 10);
  EXPECT_EQ(samples.at("skipped_lines"), 4);
  EXPECT_EQ(samples.at("overflow"), 2);

  EXPECT_EQ(j.at("quality").at("verdict"), "marginal");
  ASSERT_EQ(j.at("quality").at("issues").size(), 1u);
  EXPECT_EQ(j.at("quality").at("issues")[0].at("code"), "LOW_COVERAGE");
  EXPECT_TRUE(j.at("quality").at("issues")[0].at("message").is_string());
}

// Counts are a field only at their gain, so a result in counts names its gain code, null when
// nobody knows it (a samples file carries none); a physical unit's result has no gain to name.
TEST(ResultJson, OnlyAResultInCountsNamesItsGain) {
  ResultContext context;
  context.units = Units::counts;
  context.gain_code = 5;
  EXPECT_EQ(result_to_json(thesis_like_result(), context).at("gain_code"), 5);
  context.gain_code.reset();
  const json unknown = result_to_json(thesis_like_result(), context);
  ASSERT_TRUE(unknown.contains("gain_code"));
  EXPECT_TRUE(unknown["gain_code"].is_null());
  for (const Units physical :
       {Units::microtesla, Units::gauss, Units::milligauss, Units::unknown}) {
    context.units = physical;
    context.gain_code = 5;
    EXPECT_FALSE(result_to_json(thesis_like_result(), context).contains("gain_code"))
        << to_string(physical);
  }
}

TEST(ResultJson, RoundTripsThroughText) {
  const json j = result_to_json(thesis_like_result());
  const json back = json::parse(j.dump());
  EXPECT_EQ(back, j);
  EXPECT_EQ(back.at("units"), "unknown");
}

TEST(ResultJson, ThrowsRatherThanPrintAnyNonFiniteValue) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  // Each way a non-finite number could reach the JSON.
  const std::vector<std::pair<const char*, void (*)(fit::FitResult&, double)>> poisons = {
      {"K", [](fit::FitResult& r, double v) { r.K(1, 2) = v; }},
      {"b", [](fit::FitResult& r, double v) { r.b[0] = v; }},
      {"K_stddev", [](fit::FitResult& r, double v) { r.K_stddev(2, 2) = v; }},
      {"b_stddev", [](fit::FitResult& r, double v) { r.b_stddev[1] = v; }},
      {"field_radius", [](fit::FitResult& r, double v) { r.field_radius = v; }},
      {"target_field", [](fit::FitResult& r, double v) { r.target_field = v; }},
      {"verification.center", [](fit::FitResult& r, double v) { r.verification.center[2] = v; }},
      {"verification.radius", [](fit::FitResult& r, double v) { r.verification.radius = v; }},
      {"verification.radius_std",
       [](fit::FitResult& r, double v) { r.verification.radius_std = v; }},
      {"uncalibrated.radius", [](fit::FitResult& r, double v) { r.uncalibrated.radius = v; }},
      {"noise.sigma", [](fit::FitResult& r, double v) { r.noise_sigma = v; }},
      {"coverage.fraction", [](fit::FitResult& r, double v) { r.coverage.fraction = v; }},
      {"field_radius_stddev", [](fit::FitResult& r, double v) { r.field_radius_stddev = v; }},
      {"condition_number", [](fit::FitResult& r, double v) { r.condition_number = v; }},
      {"relative_stddev", [](fit::FitResult& r, double v) { r.relative_stddev = v; }},
  };
  for (const auto& [name, poison] : poisons) {
    for (double bad : {nan, inf, -inf}) {
      SCOPED_TRACE(std::string(name) + " = " + std::to_string(bad));
      fit::FitResult result = thesis_like_result();
      poison(result, bad);
      try {
        (void)result_to_json(result);
        ADD_FAILURE() << "no error";
      } catch (const NonFiniteValueError& error) {
        EXPECT_NE(std::string(error.what()).find(name), std::string::npos) << error.what();
      }
    }
  }
}

TEST(ResultJson, RefusalIsAnErrorObject) {
  const json j =
      refusal_to_json({fit::RefusalCode::too_few_samples, "3 samples; the full model needs 9."});
  EXPECT_EQ(j, json::parse(R"({"error":{"code":"TOO_FEW_SAMPLES",
                                         "message":"3 samples; the full model needs 9."}})"));
}

TEST(Units, ParseAndSpell) {
  EXPECT_EQ(parse_units("ut"), Units::microtesla);
  EXPECT_EQ(parse_units("uT"), Units::microtesla);
  EXPECT_EQ(parse_units("gauss"), Units::gauss);
  EXPECT_EQ(parse_units("mG"), Units::milligauss);
  EXPECT_EQ(parse_units("counts"), Units::counts);
  EXPECT_FALSE(parse_units("tesla").has_value());
  for (Units u :
       {Units::counts, Units::microtesla, Units::gauss, Units::milligauss, Units::unknown}) {
    EXPECT_EQ(parse_units(to_string(u)), u);
  }
}

// A label is sent as a JSON string: well-formed UTF-8 only, with the examples of RFC 3629
// (section 7) and the forms its section 3 forbids.
TEST(StartRequest, ALabelIsWellFormedUtf8OfAtMost200Bytes) {
  EXPECT_TRUE(valid_label(""));
  EXPECT_TRUE(valid_label("rig 3, bench \xE2\x84\xA2"));             // U+2122
  EXPECT_TRUE(valid_label("\xED\x95\x9C\xEA\xB5\xAD\xEC\x96\xB4"));  // RFC 3629's Korean
  EXPECT_TRUE(valid_label("\xF0\xA3\x8E\xB4"));                      // U+233B4, four bytes
  EXPECT_TRUE(valid_label(std::string(200, 'x')));
  EXPECT_FALSE(valid_label(std::string(201, 'x')));
  EXPECT_FALSE(valid_label("unit\xff"));          // never in UTF-8
  EXPECT_FALSE(valid_label("\xC0\xAF"));          // overlong '/'
  EXPECT_FALSE(valid_label("\xE0\x80\xAF"));      // overlong '/', three bytes
  EXPECT_FALSE(valid_label("\xED\xA0\x80"));      // a surrogate, U+D800
  EXPECT_FALSE(valid_label("\xF4\x90\x80\x80"));  // past U+10FFFF
  EXPECT_FALSE(valid_label("ab\xE2\x84"));        // cut short at the end
  EXPECT_FALSE(valid_label("\xE2\x28\xA1"));      // a continuation byte missing
}

}  // namespace
}  // namespace magcal::report
