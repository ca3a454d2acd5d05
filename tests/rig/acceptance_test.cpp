// The acceptance table judged on result JSONs built by hand, so each check's value, limit and
// pass can be compared with a number worked out here.
#include <gtest/gtest.h>

#include <map>

#include "magcal/report/acceptance.hpp"

using magcal::report::AcceptanceError;
using magcal::report::AcceptanceLimits;
using magcal::report::evaluate_acceptance;
using nlohmann::json;

namespace {

// A fit result with the fields the checks read (the shape of README.md's result JSON).
json result(double radius_std, double coverage, const char* verdict = "good",
            const char* units = "uT") {
  return {{"units", units},
          {"calibration",
           {{"b_stddev", {0.1, -0.4, 0.2}}, {"field_radius", 48.0}, {"target_field", 1.0}}},
          {"verification",
           {{"center", {0.03, 0.0, 0.04}}, {"radius", 1.01}, {"radius_std", radius_std}}},
          {"coverage", {{"fraction", coverage}}},
          {"quality", {{"verdict", verdict}}}};
}

const json* check(const json& acceptance, const std::string& name) {
  for (const json& c : acceptance["checks"])
    if (c["name"] == name) return &c;
  return nullptr;
}

// What `call` throws as an AcceptanceError, or "(no error)".
template <typename Call>
std::string message(Call&& call) {
  try {
    call();
  } catch (const AcceptanceError& error) {
    return std::string(error.what());
  }
  return std::string("(no error)");
}

}  // namespace

TEST(Acceptance, NoLimitsPassWithNoChecks) {
  const json a = evaluate_acceptance(result(0.5, 0.1), AcceptanceLimits{});
  EXPECT_TRUE(a["pass"]);
  EXPECT_TRUE(a["checks"].empty());
}

TEST(Acceptance, EachNumericCheckReadsItsValueAndComparesWithItsLimit) {
  const AcceptanceLimits limits = magcal::report::parse_acceptance_list(
      "radius_std_max=0.02,center_max=0.04,radius_min=0.98,radius_max=1.02,coverage_min=0.9,"
      "b_stddev_max=0.3");
  const json a = evaluate_acceptance(result(0.015, 0.85), limits);
  EXPECT_FALSE(a["pass"]);
  ASSERT_EQ(a["checks"].size(), 6u);
  EXPECT_EQ((*check(a, "radius_std_max"))["pass"], true);
  // |(0.03, 0, 0.04)| = 0.05 > 0.04.
  EXPECT_DOUBLE_EQ((*check(a, "center_max"))["value"].get<double>(), 0.05);
  EXPECT_EQ((*check(a, "center_max"))["pass"], false);
  EXPECT_EQ((*check(a, "radius_min"))["pass"], true);
  EXPECT_EQ((*check(a, "radius_max"))["pass"], true);
  EXPECT_EQ((*check(a, "coverage_min"))["pass"], false);
  EXPECT_DOUBLE_EQ((*check(a, "coverage_min"))["limit"].get<double>(), 0.9);
  // The largest |b_stddev| component is 0.4.
  EXPECT_DOUBLE_EQ((*check(a, "b_stddev_max"))["value"].get<double>(), 0.4);
  EXPECT_EQ((*check(a, "b_stddev_max"))["pass"], false);
}

TEST(Acceptance, FieldInMicroteslaFollowsTheResultUnits) {
  AcceptanceLimits limits;
  limits.field_ut_min = 25;
  limits.field_ut_max = 65;
  // 48 µT * 1.01 (the samples' sphere against the target) = 48.48 µT.
  const json ut = evaluate_acceptance(result(0.01, 1, "good", "uT"), limits);
  EXPECT_TRUE(ut["pass"]);
  EXPECT_NEAR((*check(ut, "field_ut_min"))["value"].get<double>(), 48.48, 1e-9);
  // 48 mG = 4.8 µT: below Earth's field.
  const json mg = evaluate_acceptance(result(0.01, 1, "good", "mG"), limits);
  EXPECT_FALSE(mg["pass"]);
  EXPECT_NEAR((*check(mg, "field_ut_min"))["value"].get<double>(), 4.848, 1e-9);
  // Counts cannot be converted: null, failed, with the reason.
  const json counts = evaluate_acceptance(result(0.01, 1, "good", "counts"), limits);
  EXPECT_FALSE(counts["pass"]);
  EXPECT_TRUE((*check(counts, "field_ut_min"))["value"].is_null());
  EXPECT_NE((*check(counts, "field_ut_min"))["reason"].get<std::string>().find("counts"),
            std::string::npos);
}

TEST(Acceptance, BStddevIsJudgedInMicroteslaWhateverUnitTheResultIsIn) {
  // The same limit in a config file means the same hard-iron uncertainty in every unit.
  AcceptanceLimits limits;
  limits.b_stddev_max = 0.3;
  // Largest |b_stddev| 0.4 uT: above 0.3 uT.
  const json ut = evaluate_acceptance(result(0.01, 1, "good", "uT"), limits);
  EXPECT_FALSE(ut["pass"]);
  EXPECT_DOUBLE_EQ((*check(ut, "b_stddev_max"))["value"].get<double>(), 0.4);
  EXPECT_EQ((*check(ut, "b_stddev_max"))["unit"], "uT");
  // 0.4 mG = 0.04 uT: passes the same limit.
  const json mg = evaluate_acceptance(result(0.01, 1, "good", "mG"), limits);
  EXPECT_TRUE(mg["pass"]);
  EXPECT_NEAR((*check(mg, "b_stddev_max"))["value"].get<double>(), 0.04, 1e-12);
  EXPECT_EQ((*check(mg, "b_stddev_max"))["unit"], "uT");
  // 0.4 G = 40 uT: far above it.
  const json gauss = evaluate_acceptance(result(0.01, 1, "good", "gauss"), limits);
  EXPECT_FALSE(gauss["pass"]);
  EXPECT_NEAR((*check(gauss, "b_stddev_max"))["value"].get<double>(), 40, 1e-9);
  // Counts have no size in uT: null, failed, with the reason.
  const json counts = evaluate_acceptance(result(0.01, 1, "good", "counts"), limits);
  EXPECT_FALSE(counts["pass"]);
  EXPECT_TRUE((*check(counts, "b_stddev_max"))["value"].is_null());
  EXPECT_NE((*check(counts, "b_stddev_max"))["reason"].get<std::string>().find("counts"),
            std::string::npos);
}

TEST(Acceptance, EveryCheckNamesTheUnitOfItsLimitAndValue) {
  const AcceptanceLimits limits = magcal::report::parse_acceptance_list(
      "radius_std_max=0.02,center_max=0.04,radius_min=0.98,radius_max=1.02,coverage_min=0.9,"
      "b_stddev_max=0.3,field_ut_min=25,field_ut_max=65,verdicts=good");
  const json a = evaluate_acceptance(result(0.015, 0.85), limits);
  ASSERT_EQ(a["checks"].size(), 9u);
  const std::map<std::string, json> expected = {
      {"radius_std_max", "calibrated"}, {"center_max", "calibrated"}, {"radius_min", "calibrated"},
      {"radius_max", "calibrated"},     {"coverage_min", "fraction"}, {"b_stddev_max", "uT"},
      {"field_ut_min", "uT"},           {"field_ut_max", "uT"},       {"verdicts", nullptr}};
  for (const json& c : a["checks"]) {
    ASSERT_TRUE(c.contains("unit")) << c.dump();
    EXPECT_EQ(c["unit"], expected.at(c["name"].get<std::string>())) << c.dump();
  }
}

// A verification has no verdict: asked of one, verdicts is refused (check_limits_apply), kept
// off a configured set (limits_for), and, if it still reaches a result without a verdict, a
// failing check with its reason, never a pass with no check.
TEST(Acceptance, VerdictsAreAllowedByNameAndApplyToFitsOnly) {
  using magcal::report::AcceptanceDocument;
  AcceptanceLimits limits;
  limits.verdicts = std::vector<std::string>{"good", "marginal"};
  EXPECT_TRUE(evaluate_acceptance(result(0.01, 1, "marginal"), limits)["pass"]);
  const json poor = evaluate_acceptance(result(0.01, 1, "poor"), limits);
  EXPECT_FALSE(poor["pass"]);
  EXPECT_EQ((*check(poor, "verdicts"))["value"], "poor");
  json verification = result(0.01, 1);
  verification.erase("quality");
  const json v = evaluate_acceptance(verification, limits);
  EXPECT_FALSE(v["pass"]);
  ASSERT_NE(check(v, "verdicts"), nullptr) << v;
  EXPECT_TRUE((*check(v, "verdicts"))["value"].is_null());
  EXPECT_NE((*check(v, "verdicts"))["reason"].get<std::string>().find("fits only"),
            std::string::npos);

  EXPECT_EQ(message([&] {
              magcal::report::check_limits_apply(limits, AcceptanceDocument::verification);
            }),
            "acceptance verdicts applies to fits only: a verification has no verdict (its "
            "calibration's was judged at the fit)");
  EXPECT_EQ(message([&] { magcal::report::check_limits_apply(limits, AcceptanceDocument::fit); }),
            "(no error)");
  limits.coverage_min = 0.5;
  const AcceptanceLimits kept =
      magcal::report::limits_for(limits, AcceptanceDocument::verification);
  EXPECT_FALSE(kept.verdicts.has_value());
  EXPECT_EQ(kept.coverage_min, 0.5);
  EXPECT_TRUE(magcal::report::limits_for(limits, AcceptanceDocument::fit).verdicts.has_value());
  for (const std::string& name : magcal::report::acceptance_check_names())
    EXPECT_EQ(magcal::report::limit_applies_to(name, AcceptanceDocument::verification),
              name != "verdicts")
        << name;
}

// residual_rms_max measures samples against a stored calibration's sphere, which only a
// verification has: set for a fit it is refused, and a config's limit is dropped from a fit's.
TEST(Acceptance, TheResidualLimitAppliesToVerificationsOnly) {
  using magcal::report::AcceptanceDocument;
  AcceptanceLimits limits = magcal::report::parse_acceptance_list("residual_rms_max=0.05");
  EXPECT_EQ(message([&] { magcal::report::check_limits_apply(limits, AcceptanceDocument::fit); }),
            "acceptance residual_rms_max applies to verifications only: a fit's result has no "
            "stored calibration to measure the samples against (use radius_std_max)");
  EXPECT_EQ(message([&] {
              magcal::report::check_limits_apply(limits, AcceptanceDocument::verification);
            }),
            "(no error)");
  EXPECT_FALSE(magcal::report::limits_for(limits, AcceptanceDocument::fit).residual_rms_max);
  EXPECT_EQ(magcal::report::limits_for(limits, AcceptanceDocument::verification).residual_rms_max,
            0.05);
  EXPECT_FALSE(magcal::report::limit_applies_to("residual_rms_max", AcceptanceDocument::fit));
  // Judged by residuals.rms over the target field.
  json verification = {{"calibration", {{"target_field", 2.0}}}, {"residuals", {{"rms", 0.08}}}};
  const json a = evaluate_acceptance(verification, limits);
  ASSERT_NE(check(a, "residual_rms_max"), nullptr) << a;
  EXPECT_DOUBLE_EQ((*check(a, "residual_rms_max"))["value"].get<double>(), 0.04);
  EXPECT_TRUE((*check(a, "residual_rms_max"))["pass"].get<bool>());
  verification["residuals"]["rms"] = 0.2;
  EXPECT_FALSE(evaluate_acceptance(verification, limits)["pass"].get<bool>());
}

TEST(Acceptance, AMissingValueFailsWithAReasonNeverANumber) {
  AcceptanceLimits limits;
  limits.coverage_min = 0.5;
  json broken = result(0.01, 1);
  broken["coverage"].erase("fraction");
  const json a = evaluate_acceptance(broken, limits);
  EXPECT_FALSE(a["pass"]);
  EXPECT_TRUE((*check(a, "coverage_min"))["value"].is_null());
  EXPECT_TRUE((*check(a, "coverage_min"))["reason"].is_string());
}

TEST(Acceptance, RequestJsonOverridesKeyByKeyAndNullClears) {
  AcceptanceLimits base;
  base.coverage_min = 0.9;
  base.radius_std_max = 0.02;
  const AcceptanceLimits merged = magcal::report::merge_acceptance_json(
      base, json{{"coverage_min", 0.5}, {"radius_std_max", nullptr}, {"verdicts", {"good"}}});
  EXPECT_EQ(merged.coverage_min, 0.5);
  EXPECT_FALSE(merged.radius_std_max.has_value());
  ASSERT_TRUE(merged.verdicts.has_value());
  EXPECT_EQ(*merged.verdicts, std::vector<std::string>{"good"});
}

TEST(Acceptance, BadKeysAndValuesAreErrorsThatNameThem) {
  EXPECT_NE(message([] { magcal::report::parse_acceptance_list("coverage=0.9"); }).find("coverage"),
            std::string::npos);
  EXPECT_NE(
      message([] { magcal::report::parse_acceptance_list("coverage_min=lots"); }).find("lots"),
      std::string::npos);
  EXPECT_NE(message([] { magcal::report::parse_acceptance_list("verdicts=great"); }).find("great"),
            std::string::npos);
  EXPECT_NE(message([] { magcal::report::parse_acceptance_list("radius_min=-1"); }).find("-1"),
            std::string::npos);
  EXPECT_NE(message([] {
              magcal::report::merge_acceptance_json({}, json{{"coverage_min", "high"}});
            }).find("coverage_min"),
            std::string::npos);
  EXPECT_NE(message([] {
              magcal::report::parse_acceptance_text("[acceptance]\nfoo = 1\n");
            }).find("line 2"),
            std::string::npos);
}

TEST(Acceptance, LimitsNoUnitCouldPassAndKeysGivenTwiceAreRefusedByEveryParser) {
  using magcal::report::merge_acceptance_json;
  using magcal::report::parse_acceptance_list;
  using magcal::report::parse_acceptance_text;
  // A coverage fraction is at most 1: coverage_min above it fails every unit.
  EXPECT_NE(message([&] {
              parse_acceptance_list("coverage_min=5");
            }).find("coverage_min: 5 is not a number from 0 to 1"),
            std::string::npos);
  EXPECT_NE(message([&] {
              parse_acceptance_text("[acceptance]\ncoverage_min = 2\n");
            }).find("line 2: acceptance coverage_min: 2 is not a number from 0 to 1"),
            std::string::npos);
  EXPECT_NE(message([&] {
              merge_acceptance_json({}, json{{"coverage_min", 5}});
            }).find("coverage_min: 5 is not a number from 0 to 1"),
            std::string::npos);
  EXPECT_EQ(parse_acceptance_list("coverage_min=1").coverage_min, 1.0);  // every section seen
  // A lower limit above its upper one, in one input or merged over the config's.
  const std::string crossed = "acceptance radius_min 1.1 is above radius_max 0.9";
  EXPECT_NE(message([&] { parse_acceptance_list("radius_min=1.1,radius_max=0.9"); }).find(crossed),
            std::string::npos);
  EXPECT_NE(message([&] {
              parse_acceptance_text("[acceptance]\nradius_max = 0.9\nradius_min = 1.1\n");
            }).find(crossed),
            std::string::npos);
  const AcceptanceLimits config = parse_acceptance_list("radius_max=0.9");
  EXPECT_NE(message([&] {
              merge_acceptance_json(config, json{{"radius_min", 1.1}});
            }).find(crossed),
            std::string::npos);
  EXPECT_NE(message([&] {
              parse_acceptance_list("field_ut_min=60,field_ut_max=30");
            }).find("field_ut_min 60 is above field_ut_max 30"),
            std::string::npos);
  EXPECT_EQ(parse_acceptance_list("radius_min=1,radius_max=1").radius_min, 1.0);  // equal is fine
  // Which of two values was meant cannot be known.
  EXPECT_NE(message([&] {
              parse_acceptance_list("coverage_min=0.5,coverage_min=0.9");
            }).find("acceptance coverage_min is set twice"),
            std::string::npos);
  EXPECT_NE(message([&] {
              parse_acceptance_text("coverage_min = 0.5\ncenter_max = 1\ncoverage_min = 0.9\n");
            }).find("line 3: acceptance coverage_min is set twice"),
            std::string::npos);
}

TEST(Acceptance, TextReadsOnlyTheAcceptanceSectionOfADaemonConfig) {
  const AcceptanceLimits limits = magcal::report::parse_acceptance_text(
      "device = /dev/ttyUSB0\n# comment\n[acceptance]\ncoverage_min = 0.8  # rig 3\n"
      "verdicts = good|marginal\n");
  EXPECT_EQ(limits.coverage_min, 0.8);
  ASSERT_TRUE(limits.verdicts.has_value());
  EXPECT_EQ(limits.verdicts->size(), 2u);
  const json round_trip = magcal::report::acceptance_limits_json(limits);
  EXPECT_EQ(round_trip["coverage_min"], 0.8);
}

// A verification with field_mismatch (a likely unit mix-up) fails acceptance whatever the
// limits, none included, with the verify message as its reason and the ratio furthest from 1
// as its value; one without it is judged by its limits alone.
TEST(Acceptance, AFieldMismatchFailsEveryVerificationAndNamesTheReason) {
  json mismatched = result(0.01, 0.9);
  mismatched["field_mismatch"] = {{"ratio", 0.9},
                                  {"radius_ratio", 0.004},
                                  {"limit", 2.0},
                                  {"message", "most likely in another unit"}};
  for (const AcceptanceLimits& limits : {AcceptanceLimits{}, [] {
                                           AcceptanceLimits l;
                                           l.coverage_min = 0.5;
                                           return l;
                                         }()}) {
    const json a = evaluate_acceptance(mismatched, limits);
    EXPECT_FALSE(a["pass"]) << a.dump(2);
    const json* row = check(a, "field_mismatch");
    ASSERT_NE(row, nullptr) << a.dump(2);
    EXPECT_FALSE((*row)["pass"]);
    EXPECT_EQ((*row)["value"], 0.004);
    EXPECT_EQ((*row)["limit"], 2.0);
    EXPECT_EQ((*row)["reason"], "most likely in another unit");
  }
  AcceptanceLimits coverage;
  coverage.coverage_min = 0.5;
  const json clean = evaluate_acceptance(result(0.01, 0.9), coverage);
  EXPECT_TRUE(clean["pass"]) << clean.dump(2);
  EXPECT_EQ(check(clean, "field_mismatch"), nullptr);
  EXPECT_TRUE(evaluate_acceptance(result(0.01, 0.9), {})["pass"]);
}

// A verification is judged by the default limits when given none, and says so; limits given
// are merged over them; a field mismatch without limits by its own check alone, as it says why.
TEST(Acceptance, AVerificationWithoutLimitsIsJudgedByTheDefaultLimits) {
  using magcal::report::evaluate_verification_acceptance;
  json verification = result(0.03, 0.9);
  verification["residuals"] = {{"rms", 0.25}};  // another unit's calibration: 0.25 of the field
  const json by_default = evaluate_verification_acceptance(verification, {});
  EXPECT_FALSE(by_default["pass"]) << by_default.dump(2);
  EXPECT_EQ(by_default["default_limits"], true);
  ASSERT_EQ(by_default["checks"].size(), 2u) << by_default.dump(2);
  EXPECT_EQ((*check(by_default, "radius_std_max"))["pass"], true);
  EXPECT_EQ((*check(by_default, "residual_rms_max"))["pass"], false);
  EXPECT_EQ(magcal::report::acceptance_limits_json(magcal::report::default_verification_limits()),
            (json{{"radius_std_max", 0.1}, {"residual_rms_max", 0.1}}));
  verification["residuals"]["rms"] = 0.02;
  EXPECT_TRUE(evaluate_verification_acceptance(verification, {})["pass"]);

  EXPECT_EQ((*check(by_default, "residual_rms_max"))["default"], true);
  EXPECT_TRUE(magcal::report::fails_default_limit(by_default));

  verification["field_mismatch"] = {
      {"ratio", 0.9}, {"radius_ratio", 0.004}, {"limit", 2.0}, {"message", "another unit"}};
  const json mismatched = evaluate_verification_acceptance(verification, {});
  EXPECT_FALSE(mismatched["pass"]);
  EXPECT_FALSE(mismatched.contains("default_limits"));
  ASSERT_EQ(mismatched["checks"].size(), 1u) << mismatched.dump(2);
  EXPECT_EQ(mismatched["checks"][0]["name"], "field_mismatch");
}

// A limit given overrides its default and leaves the other defaults in place: a station's
// coverage_min alone does not pass another unit's calibration.
TEST(Acceptance, AVerificationsGivenLimitsAreMergedOverTheDefaults) {
  using magcal::report::evaluate_verification_acceptance;
  using magcal::report::fails_default_limit;
  json verification = result(0.03, 0.9);
  verification["residuals"] = {{"rms", 0.25}};  // another unit's calibration: 0.25 of the field

  AcceptanceLimits coverage;
  coverage.coverage_min = 0.5;
  EXPECT_EQ(magcal::report::acceptance_limits_json(magcal::report::verification_limits(coverage)),
            (json{{"coverage_min", 0.5}, {"radius_std_max", 0.1}, {"residual_rms_max", 0.1}}));
  const json given = evaluate_verification_acceptance(verification, coverage);
  EXPECT_FALSE(given["pass"]) << given.dump(2);
  EXPECT_FALSE(given.contains("default_limits"));
  ASSERT_EQ(given["checks"].size(), 3u) << given.dump(2);
  EXPECT_EQ((*check(given, "coverage_min"))["pass"], true);
  EXPECT_FALSE(check(given, "coverage_min")->contains("default"));
  EXPECT_EQ((*check(given, "residual_rms_max"))["pass"], false);
  EXPECT_EQ((*check(given, "residual_rms_max"))["default"], true);
  EXPECT_TRUE(fails_default_limit(given));

  // An explicit residual limit replaces that default only: 0.3 passes, the spread default stays.
  AcceptanceLimits loose = coverage;
  loose.residual_rms_max = 0.3;
  const json overridden = evaluate_verification_acceptance(verification, loose);
  EXPECT_TRUE(overridden["pass"]) << overridden.dump(2);
  ASSERT_EQ(overridden["checks"].size(), 3u) << overridden.dump(2);
  EXPECT_EQ((*check(overridden, "residual_rms_max"))["limit"], 0.3);
  EXPECT_FALSE(check(overridden, "residual_rms_max")->contains("default"));
  EXPECT_EQ((*check(overridden, "radius_std_max"))["default"], true);
  EXPECT_FALSE(fails_default_limit(overridden));
  // A strict given limit failed is the station's failure, not a default's.
  loose.residual_rms_max = 0.2;
  const json strict = evaluate_verification_acceptance(verification, loose);
  EXPECT_FALSE(strict["pass"]);
  EXPECT_FALSE(fails_default_limit(strict));
}

// A calibration without target_field (a hand-made one, another tool's) is the unit sphere's, as
// calibration_from_json reads it: its sphere checks are judged, not failed as missing.
TEST(Acceptance, SphereChecksOfACalibrationWithoutTargetFieldAreOfTheUnitSphere) {
  json r = result(0.015, 0.95);
  r["calibration"].erase("target_field");
  const json a = evaluate_acceptance(r, magcal::report::parse_acceptance_list(
                                            "radius_std_max=0.02,radius_min=0.98,radius_max=1.02"));
  EXPECT_TRUE(a["pass"]) << a.dump(2);
  EXPECT_DOUBLE_EQ((*check(a, "radius_min"))["value"].get<double>(), 1.01);
}
