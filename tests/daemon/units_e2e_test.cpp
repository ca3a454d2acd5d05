// magcald's units end to end: binary frames converted by their own gain (also across a gain
// change mid-session), answers in uT by default, `units` in /fit, --units, the autopilot
// exports' query parameters, `magcal fit` reading the unit from GET /samples' header, and a device
// of another unit or chip swapped in at the same path, over real HTTP with the real binaries
// reading a real pty.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <filesystem>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "daemon_harness.hpp"
#include "daemon_on.hpp"
#include "linked_tty.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/sim/simulator.hpp"
#include "magcal/units.hpp"
#include "old_session_files.hpp"
#include "process_run.hpp"
#include "sim_bridge.hpp"
#include "text_files.hpp"

using namespace std::chrono_literals;
using namespace magcal::testing;  // the harness of tests/support
using nlohmann::json;

namespace {

// A bridge whose simulated sensor sits in one physical field (the simulator's default truth, in
// uT): at another gain the same field reads other counts, as a real chip's does.
std::vector<std::uint8_t> frames(std::uint8_t gain_code, int count, std::uint64_t seed) {
  magcal::sim::SimOptions o;
  o.seed = seed;
  o.rate_hz = 0;
  o.gain_code = gain_code;
  return Bridge(o).frames(count);
}

// The default HMC5883L's truth in uT (the same at every gain).
magcal::sim::TrueCalibration truth_ut() {
  return magcal::sim::true_calibration({}, magcal::protocol::Chip::hmc5883l, 1,
                                       magcal::Unit::microtesla);
}

// Collects 500 frames at gain 2 then 500 at gain 5 into one session and stops it.
void collect_with_gain_change(DaemonProcess& daemon, PtyPair& pty) {
  ASSERT_EQ(daemon.post("/start").status, 201);
  pty.write(frames(2, 500, 3));
  ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == 500; }, 20s));
  pty.write(frames(5, 500, 4));
  ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == 1000; }, 20s));
  ASSERT_EQ(daemon.post("/stop").status, 200);
}

TEST(DaemonUnits, AnswersInMicroteslaWithEachFrameConvertedByItsOwnGain) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path());
  collect_with_gain_change(*daemon, pty);

  const auto fitted = daemon->post("/fit", R"({"model": "full"})");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  const json result = fitted.json();
  EXPECT_EQ(result["units"], "uT");
  EXPECT_EQ(result["chip"], "hmc5883l");
  const double radius_ut = result["calibration"]["field_radius"].get<double>();
  // The simulator's field, inside Earth's 22..67 uT, from counts at two gains.
  const auto truth = truth_ut();
  EXPECT_GT(radius_ut, 22);
  EXPECT_LT(radius_ut, 67);
  EXPECT_NEAR(radius_ut, truth.field_radius, 0.01 * truth.field_radius);
  // Its hard iron, in uT; 0.5 uT is ~5 counts at 820 LSB/G, 1 % of the field.
  for (std::size_t i = 0; i < 3; ++i)
    EXPECT_NEAR(result["calibration"]["b"][i].get<double>(), truth.b[i], 0.5) << i;
  // Counts of two gains mixed would not lie on one ellipsoid: the fit would be poor.
  EXPECT_EQ(result["quality"]["verdict"], "good") << result["quality"].dump();
  EXPECT_LT(result["verification"]["radius_std"].get<double>(), 0.05);  // noise ~1 %

  const auto samples = daemon->get("/samples");
  EXPECT_EQ(samples.body.rfind("# chip: hmc5883l\nx_uT,y_uT,z_uT\n", 0), 0u)
      << samples.body.substr(0, 40);

  const auto in_gauss = daemon->post("/fit", R"({"model": "full", "units": "gauss"})");
  ASSERT_EQ(in_gauss.status, 200) << in_gauss.body;
  EXPECT_EQ(in_gauss.json()["units"], "gauss");
  EXPECT_NEAR(in_gauss.json()["calibration"]["field_radius"].get<double>(), radius_ut / 100,
              1e-6 * radius_ut);
  EXPECT_EQ(daemon->post("/fit", R"({"units": "counts"})").status, 409);
  EXPECT_EQ(daemon->post("/fit", R"({"units": "tesla"})").status, 400);
  // Numbers no result can carry are refused, not fitted.
  EXPECT_EQ(daemon->post("/fit", R"({"field": 1e100})").status, 400);
  EXPECT_EQ(daemon->post("/fit", R"({"field": 1e-300})").status, 400);
}

TEST(DaemonUnits, AutopilotExportsTakeTheirFrameFromTheQuery) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path());
  collect_with_gain_change(*daemon, pty);
  ASSERT_EQ(daemon->post("/fit", R"({"model": "full"})").status, 200);

  const auto ap = daemon->get("/result?format=ardupilot&external=true&orient=2");
  ASSERT_EQ(ap.status, 200) << ap.body;
  EXPECT_EQ(ap.body.find("WARNING"), std::string::npos) << ap.body;
  EXPECT_NE(ap.body.find("\nCOMPASS_ORIENT,2\n"), std::string::npos) << ap.body;
  EXPECT_NE(ap.body.find("\nCOMPASS_EXTERNAL,1\n"), std::string::npos) << ap.body;
  EXPECT_NE(ap.body.find("\nCOMPASS_SCALE,1\n"), std::string::npos) << ap.body;
  const auto px4 = daemon->get("/result?format=px4&driver=qmc5883l&external=1&orient=8");
  ASSERT_EQ(px4.status, 200) << px4.body;
  EXPECT_NE(px4.body.find("qmc5883l"), std::string::npos);
  EXPECT_NE(px4.body.find("param set CAL_MAG0_ROT 8\n"), std::string::npos) << px4.body;
  const auto c = daemon->get("/result?format=c");
  EXPECT_NE(c.body.find("Units: mag_b and m in uT"), std::string::npos) << c.body;
  EXPECT_EQ(daemon->get("/result?format=ardupilot&orient=99").status, 400);
  EXPECT_EQ(daemon->get("/result?format=ardupilot&driver=ak8963").status, 400);
  // The 400 names every driver the export takes (report's driver table).
  const auto foo = daemon->get("/result?format=c&driver=foo");
  EXPECT_EQ(foo.status, 400) << foo.body;
  EXPECT_NE(foo.body.find("driver 'foo' is not one of hmc5883l, qmc5883l"), std::string::npos)
      << foo.body;
  EXPECT_EQ(daemon->get("/result?format=ardupilot&external=maybe").status, 400);
}

// A parameter the reply would not use is a 400 saying why, never dropped: without it a misspelt
// `?fromat=px4` or a `driver` beside format=c answered as if it had been taken.
TEST(DaemonUnits, AQueryParameterTheReplyWouldNotUseIsRefused) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path());
  collect_with_gain_change(*daemon, pty);
  const auto fitted = daemon->post("/fit", R"({"model": "full"})");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  const std::string session = "/sessions/" + fitted.json()["session_id"].get<std::string>();
  const struct {
    std::string target, says;
  } cases[] = {
      {"/result?fromat=px4",
       "unknown query parameter 'fromat': GET /result takes format, driver, external, orient"},
      {"/result?formt=c", "unknown query parameter 'formt'"},
      {"/samples?frm=5", "unknown query parameter 'frm': GET /samples takes from"},
      {"/status?x=1", "GET /status takes none"},
      {"/result?driver=qmc5883l",
       "driver is an option of the ardupilot, px4 exports only; without format="},
      {session + "/result?orient=2&external=true",
       "external, orient are options of the ardupilot, px4 exports only"},
      {"/result?format=c&driver=qmc5883l", "format=c takes none"},
      {"/result?format=json&external=1", "format=json takes none"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.target);
    const auto reply = daemon->get(c.target);
    EXPECT_EQ(reply.status, 400) << reply.body;
    EXPECT_NE(reply.body.find(c.says), std::string::npos) << reply.body;
  }
  EXPECT_EQ(daemon->get("/result?format=px4&driver=qmc5883l").status, 200);
  EXPECT_EQ(daemon->get("/samples?from=5").status, 200);
}

TEST(DaemonUnits, CountsOnRequestAndThenNoAutopilotExport) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {"--units", "counts"});
  ASSERT_EQ(daemon->post("/start").status, 201);
  pty.write(frames(2, 600, 5));
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 20s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const auto fitted = daemon->post("/fit");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  EXPECT_EQ(fitted.json()["units"], "counts");
  // The hard iron in counts at gain 2, where 2 counts are 0.24 uT.
  const auto truth =
      magcal::sim::true_calibration({}, magcal::protocol::Chip::hmc5883l, 2, magcal::Unit::counts);
  EXPECT_NEAR(fitted.json()["calibration"]["b"][0].get<double>(), truth.b[0], 2.0);
  const auto refused = daemon->get("/result?format=ardupilot");
  EXPECT_EQ(refused.status, 422) << refused.body;
  EXPECT_EQ(refused.json()["error"]["code"], "UNITS_NOT_PHYSICAL");
  // The daemon's advice: its own option and a new session (this one cannot be refit in uT),
  // not `magcal fit --units`.
  const std::string advice = refused.json()["error"]["message"];
  EXPECT_NE(advice.find("record a new session under magcald's `--units uT`"), std::string::npos)
      << advice;
  EXPECT_NE(advice.find("cannot be refit in uT"), std::string::npos) << advice;
  EXPECT_EQ(advice.find("magcal fit"), std::string::npos) << advice;
  EXPECT_EQ(daemon->post("/fit", R"({"units": "uT"})").json()["error"]["code"],
            "UNITS_UNAVAILABLE");
  EXPECT_EQ(daemon->get("/samples").body.rfind("# chip: hmc5883l\nx_counts,y_counts,z_counts\n", 0),
            0u);
}

// A session stored in uT, on a sphere of `radius_ut` around `center_ut`, fitted by a daemon
// over it: GET /result?format=`format`'s reply.
HttpResult export_of_stored_sphere(const Eigen::Vector3d& center_ut, double radius_ut,
                                   const std::string& format) {
  TempDir state("magcald-export-limits");
  const std::string id = "20261223-120000-1";
  std::string csv = "x_uT,y_uT,z_uT\n";
  const double golden_angle = 3.14159265358979323846 * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < 400; ++i) {
    const double z = 1.0 - 2.0 * (i + 0.5) / 400;
    const double r = std::sqrt(1.0 - z * z) * radius_ut * (1 + 0.002 * std::sin(7.0 * i));
    csv += std::to_string(center_ut[0] + r * std::cos(golden_angle * i)) + "," +
           std::to_string(center_ut[1] + r * std::sin(golden_angle * i)) + "," +
           std::to_string(center_ut[2] + z * radius_ut) + "\n";
  }
  std::filesystem::create_directories(state.path() / "sessions" / id);
  write_text(state.path() / "sessions" / id / "samples.csv", csv);
  auto daemon = daemon_on("sim", {"--units", "uT"}, state.path());
  const auto fitted = daemon->post("/fit");
  EXPECT_EQ(fitted.status, 200) << fitted.body;
  return daemon->get("/result?format=" + format);
}

// ArduPilot refuses to arm with an offset vector longer than COMPASS_OFFS_MAX (1800 mG), each
// axis below it or not: 105 uT of hard iron on each axis is 1050 mG an axis, 1818.7 mG long.
// PX4 checks each axis (1.05 G, below its 1.3 G) and takes it.
TEST(DaemonUnits, AnArduPilotOffsetTooLongForThePreArmCheckIsA422) {
  const Eigen::Vector3d center(105, 105, 105);
  const auto refused = export_of_stored_sphere(center, 48, "ardupilot");
  EXPECT_EQ(refused.status, 422) << refused.body;
  EXPECT_EQ(refused.json()["error"]["code"], "ARDUPILOT_LIMITS") << refused.body;
  EXPECT_NE(refused.body.find("the offset's length |OFS| = 1818."), std::string::npos)
      << refused.body;
  EXPECT_NE(refused.body.find("Compass offsets too high"), std::string::npos) << refused.body;
  EXPECT_EQ(export_of_stored_sphere(center, 48, "px4").status, 200);
}

// Ascii counts stored as uT (a wrong --input-units): a field of 523 "uT", ten times Earth's. The
// 422 says the field and asks about the units, not about the offsets the same mistake scales.
TEST(DaemonUnits, AFieldTenTimesEarthsIsSaidAsAUnitsQuestion) {
  const auto refused = export_of_stored_sphere(Eigen::Vector3d(-63, -470, -39), 523, "ardupilot");
  EXPECT_EQ(refused.status, 422) << refused.body;
  EXPECT_EQ(refused.json()["error"]["code"], "ARDUPILOT_LIMITS") << refused.body;
  const std::string message = refused.json()["error"]["message"];
  EXPECT_EQ(message.rfind("the field radius 52", 0), 0u) << message;
  EXPECT_NE(message.find(": are the samples' units right?"), std::string::npos) << message;
}

// A session whose stored samples are finite but huge (a damaged or hand-made samples.csv): a fit
// in a unit where they would be infinite is refused with the reason, never fitted with inf.
TEST(DaemonUnits, AFitInAUnitWhereTheSamplesWouldBeInfiniteIsRefused) {
  TempDir state("magcald-huge");
  const std::string id = "20261223-120000-1";
  std::string csv = "x,y,z\n";
  for (int i = 0; i < 200; ++i) {
    const double a = 0.1 * i;
    const double e = 0.05 * i - 5;
    csv += std::to_string(1e308 * std::cos(a) * std::cos(e)) + "," +
           std::to_string(1e308 * std::sin(a) * std::cos(e)) + "," +
           std::to_string(1e308 * std::sin(e)) + "\n";
  }
  std::filesystem::create_directories(state.path() / "sessions" / id);
  write_text(state.path() / "sessions" / id / "samples.csv", csv);
  auto daemon = daemon_on("sim", {"--units", "ut"}, state.path());
  ASSERT_EQ(daemon->status()["session"]["samples"], 200) << daemon->status().dump();
  const auto refused = daemon->post("/fit", R"({"units": "mg"})");
  EXPECT_EQ(refused.status, 422) << refused.body;
  EXPECT_EQ(refused.json()["error"]["code"], "SAMPLES_OUT_OF_RANGE") << refused.body;
  EXPECT_NE(refused.body.find(id), std::string::npos) << refused.body;
  EXPECT_EQ(daemon->get("/result").status, 404);  // nothing was stored
}

// The page keeps no copy of the unit sizes or of Earth's range: /status sends them, and they are
// the rows of units.hpp's table (in its order, the page's choice of units) and the fit's range.
TEST(DaemonUnits, StatusSendsThePageTheUnitTableAndEarthsRangeOfTheFit) {
  DaemonConfig config;
  config.args = {"--device", "sim"};
  DaemonProcess daemon(config);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  const json status = daemon.status();
  const json& table = status["unit_table"];
  ASSERT_TRUE(table.is_array()) << status.dump();
  std::size_t row = 0;
  for (const magcal::UnitInfo& info : magcal::kUnits) {
    if (info.unit == magcal::Unit::unknown) continue;
    ASSERT_LT(row, table.size()) << info.name;
    EXPECT_EQ(table[row]["name"], info.name);
    EXPECT_EQ(table[row]["symbol"], info.symbol);
    EXPECT_EQ(table[row]["per_gauss"].get<double>(), info.per_gauss) << info.name;
    ++row;
  }
  EXPECT_EQ(row, table.size()) << table.dump();
  EXPECT_EQ(status["earth_field_ut"]["min"].get<double>(),
            magcal::fit::kEarthFieldMicrotesla.min_ut);
  EXPECT_EQ(status["earth_field_ut"]["max"].get<double>(),
            magcal::fit::kEarthFieldMicrotesla.max_ut);
}

// The simulator inside the daemon at its default options (75 Hz, the chip's default gain code),
// on either chip: the result is an Earth-like field in uT, the simulator's own.
TEST(DaemonUnits, TheSimulatorAtItsDefaultsReadsAnEarthLikeFieldOnBothChips) {
  for (const char* device : {"sim", "sim:chip=qmc5883l"}) {
    SCOPED_TRACE(device);
    DaemonConfig config;
    config.args = {"--device", device};
    DaemonProcess daemon(config);
    daemon.start();
    ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
    ASSERT_EQ(daemon.post("/start").status, 201);
    ASSERT_TRUE(wait_until([&] { return session_samples(daemon) >= 600; }, 60s))
        << daemon.log_text();
    ASSERT_EQ(daemon.post("/stop").status, 200);
    ASSERT_EQ(daemon.post("/fit").status, 200);
    const json result = daemon.get("/result").json();
    EXPECT_EQ(result["units"], "uT");
    const double radius_ut = result["calibration"]["field_radius"].get<double>();
    EXPECT_GT(radius_ut, 22) << result["calibration"].dump();  // Earth's field: 22..67 uT
    EXPECT_LT(radius_ut, 67) << result["calibration"].dump();
    const auto chip = std::string(device).find("qmc") != std::string::npos
                          ? magcal::protocol::Chip::qmc5883l
                          : magcal::protocol::Chip::hmc5883l;
    const auto truth = magcal::sim::true_calibration({}, chip, 1, magcal::Unit::microtesla);
    EXPECT_NEAR(radius_ut, truth.field_radius, 0.01 * truth.field_radius);
  }
}

}  // namespace

TEST(DaemonUnits, BStddevMaxMeansTheSameLimitInMicroteslaWhateverTheFitsUnit) {
  DaemonConfig c;
  c.args = {"--device", "sim:rate=500,seed=51"};
  DaemonProcess daemon(c);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  ASSERT_EQ(daemon.post("/start", R"({"max_samples": 1500})").status, 201);
  ASSERT_TRUE(wait_until([&] { return daemon.status().value("state", "") == "stopped"; }, 90s));
  const auto plain = daemon.post("/fit", R"({"model": "full"})");
  ASSERT_EQ(plain.status, 200) << plain.body;
  const json b_stddev = plain.json()["calibration"]["b_stddev"];
  double largest_ut = 0;
  for (const json& s : b_stddev) largest_ut = std::max(largest_ut, std::abs(s.get<double>()));
  ASSERT_GT(largest_ut, 0);
  // Half and twice the uT figure: the verdict of each limit must not depend on the unit.
  for (const double factor : {0.5, 2.0}) {
    for (const char* units : {"uT", "mG", "gauss"}) {
      const json body = {{"model", "full"},
                         {"units", units},
                         {"acceptance", {{"b_stddev_max", factor * largest_ut}}}};
      const auto fitted = daemon.post("/fit", body.dump());
      ASSERT_EQ(fitted.status, 200) << fitted.body;
      const json check = fitted.json()["acceptance"]["checks"][0];
      EXPECT_EQ(check["name"], "b_stddev_max");
      EXPECT_EQ(check["unit"], "uT") << units;
      EXPECT_NEAR(check["value"].get<double>(), largest_ut, 1e-6 * largest_ut) << units;
      EXPECT_EQ(check["pass"], factor > 1) << units << " " << check.dump();
    }
  }
}

// GET /samples names its unit in the header (x_uT,y_uT,z_uT, ...), and `magcal fit` on that CSV
// fits in that unit without being told: an export needs no --units, an agreeing --units is fine
// and a contradicting one is a usage error naming both units.
TEST(DaemonUnits, MagcalFitTakesTheUnitFromTheSamplesHeaderInEachUnit) {
  for (const magcal::Unit unit : {magcal::Unit::microtesla, magcal::Unit::gauss,
                                  magcal::Unit::milligauss, magcal::Unit::counts}) {
    const std::string name = magcal::to_string(unit);
    SCOPED_TRACE(name);
    PtyPair pty;
    auto daemon = daemon_on(pty.slave_path(), {"--units", name});
    EXPECT_EQ(daemon->status()["units"], name);
    ASSERT_EQ(daemon->post("/start").status, 201);
    pty.write(frames(2, 600, 7));
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 20s));
    ASSERT_EQ(daemon->post("/stop").status, 200);
    const auto samples = daemon->get("/samples");
    ASSERT_EQ(samples.status, 200);
    const std::string header = "# chip: hmc5883l\n" + magcal::axis_column_name(0, unit) + "," +
                               magcal::axis_column_name(1, unit) + "," +
                               magcal::axis_column_name(2, unit) + "\n";
    EXPECT_EQ(samples.body.rfind(header, 0), 0u) << samples.body.substr(0, 40);
    TempDir scratch("magcal-units-fit");
    const std::string csv = (scratch.path() / "s1.csv").string();
    write_text(csv, samples.body);

    const auto fit = [&](std::vector<std::string> args) {
      args.insert(args.begin(), {MAGCAL_PATH, "fit"});
      args.push_back(csv);
      return run(args, scratch.path());
    };
    const RunResult plain = fit({});
    ASSERT_EQ(plain.exit_code, 0) << plain.err;
    EXPECT_EQ(json::parse(plain.out)["units"], name);
    EXPECT_EQ(fit({"--units", name}).exit_code, 0);
    const std::string other = unit == magcal::Unit::gauss ? "mG" : "gauss";
    const RunResult contradicted = fit({"--input-units", other});
    EXPECT_EQ(contradicted.exit_code, 2);
    EXPECT_NE(contradicted.err.find("--units " + other + " contradicts " + csv + ", in " + name),
              std::string::npos)
        << contradicted.err;
    const RunResult ardupilot = fit({"--format", "ardupilot"});
    if (magcal::is_physical(unit)) {
      EXPECT_EQ(ardupilot.exit_code, 0) << ardupilot.err;
      EXPECT_NE(ardupilot.out.find("input units " + name), std::string::npos) << ardupilot.out;
    } else {  // counts have no fixed size in mG: refused, and for that reason
      EXPECT_EQ(ardupilot.exit_code, 1);
      EXPECT_NE(ardupilot.err.find("counts"), std::string::npos) << ardupilot.err;
    }
  }
}

namespace {

// One MotionCal Raw: line per reading of the simulated sensor in uT, as a sketch prints them
// (the magnetometer in 0.1 uT).
std::string raw_lines(int count) {
  std::string text;
  for (int i = 0; i < count; ++i) {
    const int x = 100 + i % 7, y = -200 + i % 5, z = 300 + i % 3;
    text += "Raw:0,0,8192,0,0,0," + std::to_string(x) + "," + std::to_string(y) + "," +
            std::to_string(z) + "\r\n";
  }
  return text;
}

// The daemon started with `args`, expected to refuse them: its exit status, and its log.
std::pair<int, std::string> refused_start(const std::vector<std::string>& args) {
  DaemonConfig config;
  config.args = args;
  DaemonProcess daemon(config);
  daemon.start();
  const auto status = daemon.wait_exit(10s);
  if (!status) return {-1, daemon.log_text()};
  return {exit_code(*status), daemon.log_text()};
}

constexpr const char* kMotionCalRefusal =
    "--units counts: MotionCal Raw: lines carry 0.1 uT, not register counts";

// An unasked /fit: its reply is in `units`, with a field radius between `radius_min` and
// `radius_max`, which tells a field read in the right unit from one read in another.
void expect_fit_in(DaemonProcess& daemon, const std::string& units, double radius_min,
                   double radius_max) {
  const auto fitted = daemon.post("/fit");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  EXPECT_EQ(fitted.json()["units"], units);
  const double radius = fitted.json()["calibration"]["field_radius"].get<double>();
  EXPECT_GT(radius, radius_min);
  EXPECT_LT(radius, radius_max);
}

}  // namespace

// MotionCal's integers are 0.1 uT, no register counts: the daemon stores them in uT (or gauss,
// mG) and refuses --units counts for them by the rule `magcal decode` refuses it by.
TEST(DaemonUnits, MotionCalLinesAreStoredInMicroteslaAndCountsIsRefusedAtStart) {
  // A format known at start (the simulator's own, or --format): refused before serving.
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"--device", "sim:format=motioncal,rate=200", "--units", "counts"},
        std::vector<std::string>{"--device", "sim:format=motioncal", "--format", "motioncal",
                                 "--units", "COUNTS"}}) {
    const auto [code, log] = refused_start(args);
    EXPECT_EQ(code, 2) << log;
    EXPECT_NE(log.find(kMotionCalRefusal), std::string::npos) << log;
  }

  DaemonConfig config;
  config.args = {"--device", "sim:format=motioncal,rate=200"};
  DaemonProcess daemon(config);
  start_healthy(daemon);
  ASSERT_EQ(daemon.post("/start").status, 201);
  ASSERT_TRUE(wait_until([&] { return session_samples(daemon) >= 600; }, 60s));
  ASSERT_EQ(daemon.post("/stop").status, 200);
  EXPECT_EQ(daemon.status()["units"], "uT");
  // MotionCal lines do not name their chip, nor does --chip here: the default's, said so.
  EXPECT_EQ(daemon.get("/samples").body.rfind("# chip: hmc5883l (default)\nx_uT,y_uT,z_uT\n", 0),
            0u);
  // The simulator's field in uT (48), not the 480 its 0.1 uT integers would read as counts.
  expect_fit_in(daemon, "uT", 22, 67);
}

// A --format that is not what the simulator sends would decode none of its bytes and leave the
// device stale: refused at start, both formats named, the way out said.
TEST(DaemonUnits, ASimulatorFormatOtherThanFormatIsRefusedAtStart) {
  struct Case {
    std::vector<std::string> args;
    std::string says;
  };
  for (const Case& c :
       {Case{{"--device", "sim:format=motioncal", "--format", "binary"},
             "--device sim:format=motioncal sends motioncal (sim:format=, default "
             "binary) and --format binary reads another format: give --format "
             "motioncal or auto, or sim:format=binary"},
        Case{{"--device", "sim", "--format", "ascii"}, "--device sim sends binary"}}) {
    SCOPED_TRACE(c.args[1]);
    const auto [code, log] = refused_start(c.args);
    EXPECT_EQ(code, 2) << log;
    EXPECT_NE(log.find(c.says), std::string::npos) << log;
  }
}

// Under --format auto the format is known at the first line: Raw: lines under --units counts
// are then refused, with the reason in /status, and none is stored as counts.
TEST(DaemonUnits, DetectedMotionCalLinesUnderUnitsCountsAreRefusedWithAReason) {
  PtyPair pty;
  DaemonConfig config;
  config.args = {"--device", pty.slave_path(), "--format", "auto", "--units", "counts"};
  DaemonProcess daemon(config);
  start_healthy(daemon);
  ASSERT_TRUE(wait_until([&] { return connected(daemon); }, 10s)) << daemon.log_text();
  ASSERT_EQ(daemon.post("/start").status, 201);
  pty.write(raw_lines(50));
  ASSERT_TRUE(wait_until(
      [&] { return daemon.status()["counters"]["frames_ok"].get<std::uint64_t>() == 50; }, 20s));
  const json device = daemon.status()["device"];
  EXPECT_EQ(device["format"], "motioncal");
  ASSERT_TRUE(device["error"].is_string()) << device.dump();
  EXPECT_NE(device["error"].get<std::string>().find(kMotionCalRefusal), std::string::npos)
      << device.dump();
  EXPECT_EQ(session_samples(daemon), 0u);
  EXPECT_NE(daemon.log_text().find(kMotionCalRefusal), std::string::npos);
}

// The 409 of a /fit in a unit the samples cannot be converted to names the option that decides
// their unit: --input-units for ascii lines, --units for binary frames; for a session stored
// in counts under an earlier run, with the daemon now in uT, no option: no restart changes it.
TEST(DaemonUnits, UnitsUnavailableAdviceNamesTheOptionThatDecidesTheUnit) {
  {
    DaemonConfig config;
    config.args = {"--device", "sim:format=ascii,rate=200"};
    DaemonProcess daemon(config);
    start_healthy(daemon);
    ASSERT_TRUE(wait_until([&] { return daemon.status()["device"]["format"] == "ascii"; }, 20s));
    ASSERT_EQ(daemon.post("/start").status, 201);
    ASSERT_TRUE(wait_until([&] { return session_samples(daemon) > 0; }, 20s));
    const auto refused = daemon.post("/fit", R"({"units": "uT"})");
    EXPECT_EQ(refused.status, 409) << refused.body;
    EXPECT_EQ(refused.json()["error"]["message"],
              "the samples are stored in counts and cannot be converted to uT (the device sends "
              "ascii lines, in counts by --input-units: start magcald with --input-units uT if "
              "they carry uT)");
  }
  TempDir state("magcal-units-advice");
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {"--units", "counts"}, state.path());
  ASSERT_EQ(daemon->post("/start").status, 201);
  pty.write(frames(2, 100, 11));
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 100; }, 20s));
  const std::string id = daemon->status()["session"]["id"];
  const auto refused = daemon->post("/fit", R"({"units": "mG"})");
  EXPECT_EQ(refused.status, 409) << refused.body;
  EXPECT_EQ(refused.json()["error"]["message"],
            "the samples are stored in counts and cannot be converted to mG (start magcald with "
            "--units mG)");

  daemon->send_signal(SIGTERM);
  const auto status = daemon->wait_exit(10s);
  ASSERT_TRUE(status);
  ASSERT_EQ(exit_code(*status), 0) << daemon->log_text();
  daemon = daemon_on(pty.slave_path(), {"--units", "uT"}, state.path());
  for (const char* units : {"uT", "mG"}) {
    SCOPED_TRACE(units);
    const auto stored = daemon->post("/fit", json{{"units", units}}.dump());
    EXPECT_EQ(stored.status, 409) << stored.body;
    EXPECT_EQ(stored.json()["error"]["message"],
              "the samples are stored in counts and cannot be converted to " + std::string(units) +
                  " (session " + id +
                  " was stored in counts (--input-units for ascii lines, --units for frames, "
                  "when it was recorded), which no restart changes; a session recorded with that "
                  "option set to " +
                  units + " can be)");
  }
}

// The state dir's samples.csv names its unit as GET /samples does, so `magcal fit` reads it
// without --units; a file of an older daemon ("x,y,z") still loads.
TEST(DaemonUnits, TheStoredSamplesFileNamesItsUnitAndOldFilesStillLoad) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path());
  ASSERT_EQ(daemon->post("/start").status, 201);
  pty.write(frames(2, 600, 9));
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 20s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const std::string id = daemon->status()["session"]["id"];
  const auto file = daemon->state_dir() / "sessions" / id / "samples.csv";
  // Written and synced within 0.5 s of arriving: 600 lines and the header.
  ASSERT_TRUE(wait_until(
      [&] {
        const std::string lines = read_text(file);
        return std::count(lines.begin(), lines.end(), '\n') == 601;
      },
      10s));
  const std::string text = read_text(file);
  EXPECT_EQ(text.rfind("x_uT,y_uT,z_uT\n", 0), 0u) << text.substr(0, 40);

  TempDir scratch("magcal-units-state");
  const RunResult ardupilot =
      run({MAGCAL_PATH, "fit", "--format", "ardupilot", file.string()}, scratch.path());
  EXPECT_EQ(ardupilot.exit_code, 0) << ardupilot.err;
  EXPECT_NE(ardupilot.out.find("input units uT"), std::string::npos) << ardupilot.out;

  // An older daemon's session beside it, its file headed "x,y,z", both loaded by a restart.
  const std::string old_id = "20261201-120000-1";
  const auto old_dir = daemon->state_dir() / "sessions" / old_id;
  std::filesystem::create_directories(old_dir);
  write_text(old_dir / "session.json",
             R"({"id": "20261201-120000-1", "state": "stopped", "samples": 3, "units": "uT",
                 "started_at": "2026-12-01T12:00:00Z", "stop_reason": "requested"})");
  write_text(old_dir / "samples.csv", "x,y,z\n1,2,3\n4,5,6\n7,8,9\n");
  daemon->send_signal(SIGTERM);
  const auto status = daemon->wait_exit(10s);
  ASSERT_TRUE(status);
  EXPECT_EQ(exit_code(*status), 0) << daemon->log_text();
  daemon->start();
  ASSERT_TRUE(daemon->wait_healthy()) << daemon->log_text();
  const json sessions = daemon->get("/sessions").json();
  std::map<std::string, std::uint64_t> samples;
  for (const json& s : sessions["sessions"]) samples[s["id"]] = s["samples"];
  EXPECT_EQ(samples[id], 600u) << sessions.dump();
  EXPECT_EQ(samples[old_id], 3u) << sessions.dump();
  EXPECT_TRUE(daemon->status()["storage"]["set_aside"].empty()) << daemon->status().dump();
  EXPECT_EQ(read_text(old_dir / "samples.csv"), "x,y,z\n1,2,3\n4,5,6\n7,8,9\n");
  EXPECT_EQ(read_text(file), text);
}

namespace {

// `count` uT rows on a sphere of 50 uT off centre, a spiral over it: enough for a fit.
std::string sphere_rows_ut(int count) {
  std::string text;
  for (int i = 0; i < count; ++i) {
    const double u = -1 + 2.0 * (i + 0.5) / count;
    const double phi = 2.39996 * i;  // golden angle, radians
    const double s = std::sqrt(1 - u * u);
    text += std::to_string(50 * s * std::cos(phi) + 10) + "," +
            std::to_string(50 * s * std::sin(phi) - 5) + "," + std::to_string(50 * u + 3) + "\n";
  }
  return text;
}

}  // namespace

// Before "default" existed magcald wrote "configured" for its default chip too, and before that
// no chip_source at all: such a session reads as "unrecorded", a chip that may be the default,
// and warns as the default does (its /samples line, its result, its px4 export, `magcal fit` of
// the download). A file written since (format_version 2, or a version 1 file with
// result_acceptance, a later key) keeps its exact value; "device" and "default" were always
// exact. The first case is session.json as the writer before the three-way value wrote it.
TEST(DaemonUnits, AnOldSessionsConfiguredChipReadsAsMaybeTheDefault) {
  const std::string old_keys = magcal::testing::old_writer_session_keys();
  for (const auto& c : magcal::testing::old_chip_source_cases()) {
    SCOPED_TRACE(c.saved);
    TempDir state("magcal-units-old-chip");
    const std::string id = "20261201-120000-1";
    const auto dir = state.path() / "sessions" / id;
    std::filesystem::create_directories(dir);
    write_text(dir / "session.json", R"({"id": ")" + id + R"(", )" + old_keys + c.saved + "}\n");
    write_text(dir / "samples.csv", "x_uT,y_uT,z_uT\n" + sphere_rows_ut(600));
    PtyPair pty;  // a device that sends nothing
    DaemonConfig config;
    config.args = {"--device", pty.slave_path()};
    config.state_dir = state.path();
    auto daemon = std::make_unique<DaemonProcess>(config);
    start_healthy(*daemon);
    EXPECT_EQ(daemon->get("/sessions/" + id).json()["chip_source"], c.shown);
    EXPECT_TRUE(daemon->get("/sessions/" + id).json()["gain_code"].is_null()) << "not recorded";
    const auto samples = daemon->get("/samples");
    ASSERT_EQ(samples.status, 200);
    const std::string suffix =
        std::string(c.shown) == "device" ? "" : std::string(" (") + c.shown + ")";
    EXPECT_EQ(samples.body.substr(0, samples.body.find('\n')), "# chip: hmc5883l" + suffix);
    const bool maybe_default = std::string(c.shown) == "unrecorded";
    if (maybe_default) {
      const auto fitted = daemon->post("/fit");
      ASSERT_EQ(fitted.status, 200) << fitted.body;
      EXPECT_EQ(fitted.json()["chip_source"], "unrecorded");
      const auto own = daemon->get("/sessions/" + id + "/result?format=px4");
      ASSERT_EQ(own.status, 200) << own.body;
      EXPECT_NE(own.body.find("\n# chip: hmc5883l (configured or default: not recorded; the frame "
                              "may be wrong)\n"),
                std::string::npos)
          << own.body;
      // Rewritten by this magcald (the fit), the session stays unrecorded across a restart.
      daemon->send_signal(SIGTERM);
      const auto status = daemon->wait_exit(10s);
      ASSERT_TRUE(status);
      ASSERT_EQ(exit_code(*status), 0) << daemon->log_text();
      const json rewritten = json::parse(read_text(dir / "session.json"));
      EXPECT_EQ(rewritten["format_version"], 2);
      EXPECT_EQ(rewritten["chip_source"], "unrecorded");
      daemon = std::make_unique<DaemonProcess>(config);
      start_healthy(*daemon);
      EXPECT_EQ(daemon->get("/sessions/" + id).json()["chip_source"], "unrecorded");
    }
    // `magcal fit` of the download warns as for the default, but says why it may be one.
    TempDir scratch("magcal-units-old-chip-fit");
    const std::string csv = (scratch.path() / "samples.csv").string();
    write_text(csv, samples.body);
    const RunResult offline = run({MAGCAL_PATH, "fit", "--format", "px4", csv}, scratch.path());
    ASSERT_EQ(offline.exit_code, 0) << offline.err;
    if (maybe_default) {
      EXPECT_NE(offline.err.find("warning: the px4 export is written in the hmc5883l driver's "
                                 "frame, a guess: the file's chip may be magcald's default: its "
                                 "session was saved by an older magcald"),
                std::string::npos)
          << offline.err;
      EXPECT_NE(offline.out.find("\n# chip: hmc5883l (configured or default: not recorded; the "
                                 "frame may be wrong)\n"),
                std::string::npos)
          << offline.out;
      const RunResult told =
          run({MAGCAL_PATH, "fit", "--format", "px4", "--driver", "hmc5883l", csv}, scratch.path());
      EXPECT_EQ(told.exit_code, 0) << told.err;
      EXPECT_EQ(told.err, "") << "--driver settles it";
      EXPECT_NE(told.out.find("\n# chip: hmc5883l (configured or default: not recorded)\n"),
                std::string::npos)
          << told.out;
    } else if (std::string(c.shown) != "default") {
      EXPECT_EQ(offline.err, "");
    }
  }
}

// A fit stored by that older writer says "configured" in its result.json (and in
// latest_result.json) even for the default chip. Its session reads "unrecorded", and so do the
// result served and the px4 and ardupilot exports' chip line; every other byte of the exports is
// what this magcald serves for a fit it stored itself. A writer that told the default apart
// keeps its "configured".
TEST(DaemonUnits, AnOldWritersStoredFitIsServedWithItsSessionsChipSource) {
  const struct {
    std::string saved;       // session.json's members after the old writer's keys
    const char* configured;  // its chip source as this magcald reads it
  } cases[] = {{R"(, "chip_source": "configured", "format_version": 1)", "unrecorded"},
               {R"(, "chip_source": "configured", "format_version": 2)", "configured"}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.saved);
    TempDir state("magcal-units-old-fit");
    const std::string id = "20261201-120000-1";
    const auto dir = state.path() / "sessions" / id;
    std::filesystem::create_directories(dir);
    const std::string session_json = R"({"id": ")" + id + R"(", )" +
                                     magcal::testing::old_writer_session_keys() + c.saved + "}\n";
    write_text(dir / "session.json", session_json);
    write_text(dir / "samples.csv", "x_uT,y_uT,z_uT\n" + sphere_rows_ut(600));
    PtyPair pty;  // a device that sends nothing
    DaemonConfig config;
    config.args = {"--device", pty.slave_path()};
    config.state_dir = state.path();
    const std::vector<std::string> routes = {
        "/result", "/result?format=px4", "/result?format=ardupilot",
        "/sessions/" + id + "/result?format=px4", "/sessions/" + id + "/result?format=ardupilot"};
    std::map<std::string, std::string> own;  // each route's reply for a fit this magcald stored
    {
      auto daemon = std::make_unique<DaemonProcess>(config);
      start_healthy(*daemon);
      const auto fitted = daemon->post("/fit");
      ASSERT_EQ(fitted.status, 200) << fitted.body;
      ASSERT_EQ(fitted.json()["chip_source"], c.configured);
      for (const auto& route : routes) {
        const auto reply = daemon->get(route);
        ASSERT_EQ(reply.status, 200) << route << ": " << reply.body;
        own[route] = reply.body;
      }
      daemon->send_signal(SIGTERM);
      ASSERT_TRUE(daemon->wait_exit(10s));
    }
    // The files as the older writer left them: its session.json, "configured" in its results.
    write_text(dir / "session.json", session_json);
    for (const auto& file : {dir / "result.json", state.path() / "latest_result.json"}) {
      json stored = json::parse(read_text(file));
      ASSERT_TRUE(stored["result"].is_object()) << file;
      stored["result"]["chip_source"] = "configured";
      write_text(file, stored.dump(2) + "\n");
    }
    auto daemon = std::make_unique<DaemonProcess>(config);
    start_healthy(*daemon);
    EXPECT_EQ(daemon->get("/sessions/" + id).json()["chip_source"], c.configured);
    for (const auto& route : routes) {
      SCOPED_TRACE(route);
      const auto reply = daemon->get(route);
      ASSERT_EQ(reply.status, 200) << reply.body;
      EXPECT_EQ(reply.body, own[route]);
    }
    EXPECT_EQ(daemon->get("/sessions/" + id + "/result").json()["chip_source"], c.configured);
    EXPECT_EQ(daemon->get("/results").json()["results"][0]["result"]["chip_source"], c.configured);
    if (std::string(c.configured) == "unrecorded") {
      EXPECT_NE(own["/result?format=px4"].find("\n# chip: hmc5883l (configured or default: not "
                                               "recorded; the frame may be wrong)\n"),
                std::string::npos)
          << own["/result?format=px4"];
    }
  }
}

// A session keeps its unit and chip when magcald restarts with another --units and --chip:
// /samples names the unit its rows are in (the session's, as its samples.csv), not the daemon's
// new one, and a fit converts them from that unit and names the session's chip.
TEST(DaemonUnits, ASessionStoredUnderAnotherUnitsKeepsItsUnitAndChipAfterARestart) {
  TempDir state("magcal-units-restart");
  PtyPair pty;
  DaemonConfig first;
  first.args = {"--device", pty.slave_path()};
  first.state_dir = state.path();
  auto daemon = std::make_unique<DaemonProcess>(first);
  start_healthy(*daemon);
  ASSERT_EQ(daemon->post("/start").status, 201);
  pty.write(frames(2, 300, 9));
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 300; }, 20s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const std::string before = daemon->get("/samples").body;
  const auto first_fit = daemon->post("/fit");
  ASSERT_EQ(first_fit.status, 200) << first_fit.body;
  const double radius_ut = first_fit.json()["calibration"]["field_radius"].get<double>();
  const std::string chip = first_fit.json()["chip"].get<std::string>();
  daemon->send_signal(SIGTERM);  // a clean stop writes everything
  const auto status = daemon->wait_exit(10s);
  ASSERT_TRUE(status);
  ASSERT_EQ(exit_code(*status), 0) << daemon->log_text();

  DaemonConfig second = first;
  const std::string other_chip = chip == "qmc5883l" ? "hmc5883l" : "qmc5883l";
  second.args.insert(second.args.end(), {"--units", "gauss", "--chip", other_chip});
  daemon = std::make_unique<DaemonProcess>(second);
  start_healthy(*daemon);
  EXPECT_EQ(daemon->status()["units"], "gauss");
  const std::string after = daemon->get("/samples").body;
  EXPECT_NE(after.find("\nx_uT,y_uT,z_uT\n"), std::string::npos) << after.substr(0, 60);
  EXPECT_EQ(after, before);

  // Without "units" the fit is in the daemon's gauss, converted from the session's uT.
  const auto in_gauss = daemon->post("/fit");
  ASSERT_EQ(in_gauss.status, 200) << in_gauss.body;
  EXPECT_EQ(in_gauss.json()["units"], "gauss");
  EXPECT_NEAR(in_gauss.json()["calibration"]["field_radius"].get<double>(), radius_ut / 100,
              1e-6 * radius_ut);
  EXPECT_EQ(in_gauss.json()["chip"], chip);
  const auto in_ut = daemon->post("/fit", R"({"units": "uT"})");
  ASSERT_EQ(in_ut.status, 200) << in_ut.body;
  EXPECT_NEAR(in_ut.json()["calibration"]["field_radius"].get<double>(), radius_ut,
              1e-6 * radius_ut);
  // The session's uT samples cannot become counts, whatever the daemon's unit.
  EXPECT_EQ(daemon->post("/fit", R"({"units": "counts"})").status, 409);
}

namespace {

// The line of an export that names its frame ("# Frame: the qmc5883l driver's ...").
std::string frame_line(const std::string& text) {
  const std::size_t at = text.find("# Frame: ");
  return at == std::string::npos ? std::string() : text.substr(at, text.find('\n', at) - at);
}

}  // namespace

// GET /samples names the session's chip ("# chip: qmc5883l" before its header), so `magcal fit
// --format px4` on that CSV writes the frame the daemon's own px4 export does; a file naming no
// chip gets the default driver's frame with a warning that it is a guess, unless --driver.
TEST(DaemonUnits, MagcalFitTakesTheDriverFromTheChipTheSamplesName) {
  auto daemon = daemon_on("sim:rate=500,seed=5", {"--chip", "qmc5883l"});
  ASSERT_EQ(daemon->post("/start").status, 201);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) >= 600; }, 30s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  ASSERT_EQ(daemon->post("/fit").status, 200);
  const auto own = daemon->get("/result?format=px4");
  ASSERT_EQ(own.status, 200) << own.body;
  const std::string frame = frame_line(own.body);
  EXPECT_NE(frame.find("the qmc5883l driver's"), std::string::npos) << own.body;

  const auto samples = daemon->get("/samples");
  ASSERT_EQ(samples.status, 200);
  EXPECT_EQ(samples.body.rfind("# chip: qmc5883l\nx_uT,y_uT,z_uT\n", 0), 0u)
      << samples.body.substr(0, 40);
  TempDir scratch("magcal-chip-fit");
  const std::string csv = (scratch.path() / "q.csv").string();
  write_text(csv, samples.body);
  const std::string bare = (scratch.path() / "bare.csv").string();
  write_text(bare, samples.body.substr(samples.body.find('\n') + 1));  // without the chip line
  const auto fit = [&](const std::string& file, std::vector<std::string> args) {
    args.insert(args.begin(), {MAGCAL_PATH, "fit", "--format", "px4"});
    args.push_back(file);
    return run(args, scratch.path());
  };

  const RunResult named = fit(csv, {});
  ASSERT_EQ(named.exit_code, 0) << named.err;
  EXPECT_EQ(frame_line(named.out), frame);
  EXPECT_EQ(named.err, "");
  EXPECT_NE(named.out.find("# chip: qmc5883l"), std::string::npos) << named.out;

  const RunResult guessed = fit(bare, {});
  ASSERT_EQ(guessed.exit_code, 0) << guessed.err;
  EXPECT_NE(frame_line(guessed.out).find("the hmc5883l driver's"), std::string::npos);
  EXPECT_NE(guessed.err.find("warning: the px4 export is written in the hmc5883l driver's frame, "
                             "a guess: the file does not name its chip"),
            std::string::npos)
      << guessed.err;

  const RunResult told = fit(bare, {"--driver", "qmc5883l"});
  ASSERT_EQ(told.exit_code, 0) << told.err;
  EXPECT_EQ(frame_line(told.out), frame);
  EXPECT_EQ(told.err, "");
}

// Only a binary bridge identifies its chip; MotionCal and ascii lines do not. /samples says who
// named it: "# chip: hmc5883l" from the binary simulator's frames, "(configured)" for a text
// device whose chip the operator named (--chip, the config file's `chip =`, the sim spec's
// chip=), "(default)" when nobody did. `magcal fit --format px4` warns that only the last's frame
// is a guess, as it does for a file naming no chip. The daemon's own px4 export and result say
// the same.
TEST(DaemonUnits, TheSamplesChipLineSaysWhoNamedTheChip) {
  TempDir scratch("magcal-chip-source");
  const std::string conf = (scratch.path() / "magcald.conf").string();
  write_text(conf, "chip = qmc5883l\n");
  struct Case {
    std::vector<std::string> args;
    const char* format;  // /status device.format once detected
    const char* line;    // /samples' first line
    const char* source;  // the session's chip_source
    const char* export_chip_line;
  };
  const Case cases[] = {
      {{"--device", "sim:rate=500,seed=5"},
       "binary",
       "# chip: hmc5883l",
       "device",
       "# chip: hmc5883l (identified by the device)"},
      {{"--device", "sim:format=ascii,rate=500,seed=5"},
       "ascii",
       "# chip: hmc5883l (default)",
       "default",
       nullptr},
      {{"--device", "sim:format=motioncal,rate=500,seed=5"},
       "motioncal",
       "# chip: hmc5883l (default)",
       "default",
       "# chip: hmc5883l (default: the device did not identify it; the frame may be wrong)"},
      {{"--device", "sim:format=motioncal,rate=500,seed=5", "--chip", "hmc5883l"},
       "motioncal",
       "# chip: hmc5883l (configured)",
       "configured",
       "# chip: hmc5883l (configured: the device did not identify it)"},
      {{"--device", "sim:format=motioncal,rate=500,seed=5", "--config", conf},
       "motioncal",
       "# chip: qmc5883l (configured)",
       "configured",
       "# chip: qmc5883l (configured: the device did not identify it)"},
      // The packaged config names no chip, so its text devices warn as an unnamed chip does.
      {{"--config", MAGCAL_SHIPPED_CONF, "--device", "sim:format=motioncal,rate=500,seed=5"},
       "motioncal",
       "# chip: hmc5883l (default)",
       "default",
       "# chip: hmc5883l (default: the device did not identify it; the frame may be wrong)"},
      {{"--device", "sim:format=motioncal,rate=500,seed=5,chip=hmc5883l"},
       "motioncal",
       "# chip: hmc5883l (configured)",
       "configured",
       "# chip: hmc5883l (configured: the device did not identify it)"},
  };
  for (const Case& c : cases) {
    std::string args;
    for (const std::string& arg : c.args) args += " " + arg;
    SCOPED_TRACE(args);
    DaemonConfig config;
    config.args = c.args;
    DaemonProcess daemon(config);
    start_healthy(daemon);
    ASSERT_TRUE(wait_until([&] { return daemon.status()["device"]["format"] == c.format; }, 20s));
    ASSERT_EQ(daemon.post("/start").status, 201);
    ASSERT_TRUE(wait_until([&] { return session_samples(daemon) >= 600; }, 30s));
    ASSERT_EQ(daemon.post("/stop").status, 200);
    EXPECT_EQ(daemon.status()["session"]["chip_source"], c.source);
    const auto samples = daemon.get("/samples");
    ASSERT_EQ(samples.status, 200);
    EXPECT_EQ(samples.body.substr(0, samples.body.find('\n')), c.line);
    if (c.export_chip_line == nullptr) continue;  // counts: no autopilot export to write
    const std::string chip = std::string(c.line).substr(8, 8);  // "# chip: " NAME
    const auto fitted = daemon.post("/fit");
    ASSERT_EQ(fitted.status, 200) << fitted.body;
    EXPECT_EQ(fitted.json()["chip"], chip);
    EXPECT_EQ(fitted.json()["chip_source"], c.source);
    const auto own = daemon.get("/result?format=px4");
    ASSERT_EQ(own.status, 200) << own.body;
    EXPECT_NE(own.body.find(std::string("\n") + c.export_chip_line + "\n"), std::string::npos)
        << own.body;
    const std::string csv = (scratch.path() / "samples.csv").string();
    write_text(csv, samples.body);
    const RunResult offline = run({MAGCAL_PATH, "fit", "--format", "px4", csv}, scratch.path());
    ASSERT_EQ(offline.exit_code, 0) << offline.err;
    EXPECT_NE(frame_line(offline.out).find("the " + chip + " driver's"), std::string::npos);
    EXPECT_NE(offline.out.find(std::string("\n") + c.export_chip_line + "\n"), std::string::npos)
        << offline.out;
    if (std::string(c.source) != "default") {
      EXPECT_EQ(offline.err, "");
    } else {
      EXPECT_NE(offline.err.find("warning: the px4 export is written in the hmc5883l driver's "
                                 "frame, a guess: the file's chip is magcald's default, neither "
                                 "identified by the device nor named by --chip"),
                std::string::npos)
          << offline.err;
      const RunResult told =
          run({MAGCAL_PATH, "fit", "--format", "px4", "--driver", "hmc5883l", csv}, scratch.path());
      EXPECT_EQ(told.exit_code, 0) << told.err;
      EXPECT_EQ(told.err, "") << "--driver settles it";
      EXPECT_NE(told.out.find("\n# chip: hmc5883l (default: the device did not identify it)\n"),
                std::string::npos)
          << "the frame is --driver's, not the chip's: " << told.out;
    }
  }
}

namespace {

// `count` ascii lines of raw counts on an ellipsoid (radii ~500 counts, off centre), as a
// sketch printing register values does.
std::string count_lines(int count) {
  std::string text;
  for (int i = 0; i < count; ++i) {
    const double u = -1 + 2.0 * (i + 0.5) / count;  // a spiral over the sphere
    const double phi = 2.39996 * i;                 // golden angle, radians
    const double s = std::sqrt(1 - u * u);
    text += std::to_string(static_cast<int>(500 * s * std::cos(phi) + 100)) + "," +
            std::to_string(static_cast<int>(450 * s * std::sin(phi) - 50)) + "," +
            std::to_string(static_cast<int>(520 * u + 30)) + "\n";
  }
  return text;
}

// What a session's units look like from outside: the session object, /samples' header, the
// state dir's samples.csv header and an unasked /fit.
void expect_session_in_counts(DaemonProcess& daemon, const std::string& id) {
  EXPECT_EQ(daemon.get("/sessions/" + id).json()["units"], "counts");
  const std::string samples = daemon.get("/samples").body;
  EXPECT_NE(samples.find("\nx_counts,y_counts,z_counts\n"), std::string::npos)
      << samples.substr(0, 60);
  const std::string file = read_text(daemon.state_dir() / "sessions" / id / "samples.csv");
  EXPECT_EQ(file.rfind("x_counts,y_counts,z_counts\n", 0), 0u) << file.substr(0, 40);
  // The lines' own radius (~490 counts), not those counts read as uT and converted.
  expect_fit_in(daemon, "counts", 400, 600);
}

// magcald on `tty`'s link, --format auto, reopening it within 0.2 s of a swap.
DaemonConfig daemon_config(const LinkedTty& tty) {
  DaemonConfig config;
  config.args = {"--device", tty.path().string(), "--reconnect-max", "0.2"};
  return config;
}

// A device swapped on the rig: `tty` unplugged and another plugged in at the same path.
// Returns once `daemon` has seen the old one go and opened the new one.
void swap(LinkedTty& tty, const DaemonProcess& daemon) {
  tty.unplug();
  ASSERT_TRUE(wait_until([&] { return !connected(daemon); }, 5s)) << daemon.log_text();
  tty.plug();
  ASSERT_TRUE(wait_until([&] { return connected(daemon); }, 5s)) << daemon.log_text();
}

// A QMC5883L bridge's simulator at its first range, sending as fast as it is asked.
magcal::sim::SimOptions qmc5883l_bridge() {
  magcal::sim::SimOptions qmc;
  qmc.chip = magcal::protocol::Chip::qmc5883l;
  qmc.gain_code = 0;
  qmc.rate_hz = 0;
  return qmc;
}

}  // namespace

// Under --format auto the unit is known at the first line: a session started before it (then
// in --units' uT) takes the unit of its first samples, ascii counts, everywhere it is named,
// also after a restart.
TEST(DaemonUnits, ASessionStartedBeforeTheFirstLineTakesTheUnitOfItsSamples) {
  TempDir state("magcal-units-early-start");
  PtyPair pty;
  DaemonConfig config;
  config.args = {"--device", pty.slave_path()};  // --format auto, --input-units counts, --units uT
  config.state_dir = state.path();
  auto daemon = std::make_unique<DaemonProcess>(config);
  start_healthy(*daemon);
  ASSERT_TRUE(wait_until([&] { return connected(*daemon); }, 10s)) << daemon->log_text();
  const auto started = daemon->post("/start");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  const auto file = state.path() / "sessions" / id / "samples.csv";
  // Opened at the start with the unit then expected.
  ASSERT_TRUE(wait_until([&] { return std::filesystem::exists(file); }, 10s));
  EXPECT_EQ(read_text(file).rfind("x_uT,y_uT,z_uT\n", 0), 0u);
  pty.write(count_lines(600));
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 20s));
  EXPECT_EQ(daemon->status()["device"]["format"], "ascii");
  EXPECT_EQ(daemon->status()["session"]["units"], "counts");
  ASSERT_EQ(daemon->post("/stop").status, 200);
  ASSERT_TRUE(wait_until(
      [&] {
        const std::string lines = read_text(file);
        return std::count(lines.begin(), lines.end(), '\n') == 601;
      },
      10s));
  expect_session_in_counts(*daemon, id);
  EXPECT_TRUE(daemon->status()["storage"]["rewritten"].empty()) << "no damage to report";

  daemon->send_signal(SIGTERM);
  const auto status = daemon->wait_exit(10s);
  ASSERT_TRUE(status);
  ASSERT_EQ(exit_code(*status), 0) << daemon->log_text();
  daemon = std::make_unique<DaemonProcess>(config);
  start_healthy(*daemon);
  EXPECT_EQ(session_samples(*daemon), 600u);
  expect_session_in_counts(*daemon, id);
}

// A binary QMC5883L bridge unplugged and a text device (counts) plugged in at the same path:
// what the daemon knew of the first is not said of the second. The session collecting across
// the swap stops rather than mix uT and counts, and the next session names the configured chip
// and the counts of its samples.
TEST(DaemonUnits, ADeviceSwappedAtTheSamePathIsNotTakenForTheOldOne) {
  LinkedTty tty("magcal-units-swap");
  DaemonProcess daemon(daemon_config(tty));
  start_healthy(daemon);
  ASSERT_TRUE(wait_until([&] { return connected(daemon); }, 10s)) << daemon.log_text();
  Bridge bridge(qmc5883l_bridge());
  bridge.send(tty.pty(), 10);
  ASSERT_TRUE(wait_until([&] { return daemon.status()["device"]["chip"] == "qmc5883l"; }, 10s));
  const auto first = daemon.post("/start");
  ASSERT_EQ(first.status, 201) << first.body;
  EXPECT_EQ(first.json()["chip"], "qmc5883l");
  EXPECT_EQ(first.json()["units"], "uT");
  bridge.send(tty.pty(), 100);
  ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == 100; }, 10s));

  ASSERT_NO_FATAL_FAILURE(swap(tty, daemon));
  json device = daemon.status()["device"];
  EXPECT_EQ(device["format"], "auto") << device.dump();    // detected anew
  EXPECT_EQ(device["chip"], "hmc5883l") << device.dump();  // --chip's: nothing names one yet

  tty.pty().write(count_lines(20));
  ASSERT_TRUE(wait_until([&] { return daemon.status()["session"]["state"] == "stopped"; }, 10s));
  json session = daemon.status()["session"];
  EXPECT_EQ(session["stop_reason"], "units_changed") << session.dump();
  EXPECT_EQ(session["samples"], 100) << "no counts among its uT samples";
  EXPECT_EQ(session["units"], "uT");
  EXPECT_NE(daemon.log_text().find("samples in counts arrived after 100 in uT"), std::string::npos)
      << daemon.log_text();

  const auto second = daemon.post("/start");
  ASSERT_EQ(second.status, 201) << second.body;
  EXPECT_EQ(second.json()["chip"], "hmc5883l");
  EXPECT_EQ(second.json()["chip_source"], "default");
  tty.pty().write(count_lines(50));
  ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == 50; }, 10s));
  session = daemon.status()["session"];
  EXPECT_EQ(session["units"], "counts") << session.dump();
  EXPECT_EQ(session["chip"], "hmc5883l") << session.dump();
  EXPECT_EQ(session["chip_source"], "default") << session.dump();
  EXPECT_EQ(daemon.status()["device"]["format"], "ascii");
}

// An HMC5883L bridge unplugged and a QMC5883L bridge plugged in at the same path, in the same
// unit: the session collecting across the swap stops with its HMC samples only (a fit and the
// exports take one chip's axes), says why, and the next session is the QMC's.
TEST(DaemonUnits, AnotherChipPluggedInMidSessionStopsItWithItsOwnSamplesOnly) {
  LinkedTty tty("magcal-chip-swap");
  const TempDir state("magcal-chip-swap-state");
  DaemonConfig config = daemon_config(tty);
  config.state_dir = state.path();
  DaemonProcess daemon(config);
  start_healthy(daemon);
  ASSERT_TRUE(wait_until([&] { return connected(daemon); }, 10s)) << daemon.log_text();
  magcal::sim::SimOptions hmc;
  hmc.seed = 5;
  hmc.rate_hz = 0;
  Bridge bridge(hmc);
  bridge.send(tty.pty(), 10);
  ASSERT_TRUE(wait_until([&] { return daemon.status()["device"]["format"] == "binary"; }, 10s));
  const auto first = daemon.post("/start");
  ASSERT_EQ(first.status, 201) << first.body;
  const std::string id = first.json()["id"];
  EXPECT_EQ(first.json()["chip"], "hmc5883l");
  EXPECT_EQ(first.json()["chip_source"], "device");
  bridge.send(tty.pty(), 600);
  ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == 600; }, 20s));
  const auto hmc_samples = daemon.get("/samples");
  ASSERT_EQ(hmc_samples.status, 200);
  ASSERT_EQ(hmc_samples.body.rfind("# chip: hmc5883l\nx_uT,y_uT,z_uT\n", 0), 0u)
      << hmc_samples.body.substr(0, 40);

  ASSERT_NO_FATAL_FAILURE(swap(tty, daemon));
  magcal::sim::SimOptions qmc = qmc5883l_bridge();
  qmc.seed = 6;
  Bridge other(qmc);
  other.send(tty.pty(), 100);
  ASSERT_TRUE(wait_until([&] { return daemon.status()["session"]["state"] == "stopped"; }, 10s))
      << daemon.log_text();
  const json status = daemon.status();
  EXPECT_EQ(status["device"]["chip"], "qmc5883l") << status["device"].dump();
  for (const json& session : {status["session"], daemon.get("/sessions/" + id).json()}) {
    EXPECT_EQ(session["id"], id);
    EXPECT_EQ(session["stop_reason"], "chip_changed") << session.dump();
    EXPECT_EQ(session["samples"], 600) << "no QMC5883L sample among its HMC5883L ones";
    EXPECT_EQ(session["chip"], "hmc5883l");
    EXPECT_EQ(session["chip_source"], "device");
  }
  EXPECT_NE(daemon.log_text().find("samples of qmc5883l arrived after 600 of hmc5883l"),
            std::string::npos)
      << daemon.log_text();
  const auto fitted = daemon.post("/fit", R"({"model": "full"})");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  EXPECT_EQ(fitted.json()["session_id"], id);
  EXPECT_EQ(fitted.json()["chip"], "hmc5883l");
  EXPECT_EQ(fitted.json()["quality"]["verdict"], "good") << fitted.json()["quality"].dump();

  const auto second = daemon.post("/start");
  ASSERT_EQ(second.status, 201) << second.body;
  EXPECT_EQ(second.json()["chip"], "qmc5883l");
  EXPECT_EQ(second.json()["chip_source"], "device");
  other.send(tty.pty(), 50);
  ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == 50; }, 10s));
  const json session = daemon.status()["session"];
  EXPECT_EQ(session["chip"], "qmc5883l") << session.dump();
  EXPECT_EQ(session["state"], "collecting") << session.dump();
  // The stopped session read back from its samples.csv: exactly the HMC5883L rows sent before.
  const auto stored = daemon.get("/sessions/" + id + "/samples");
  ASSERT_EQ(stored.status, 200) << stored.body.substr(0, 200);
  EXPECT_EQ(stored.body, hmc_samples.body);
}

// A MotionCal sketch unplugged and a binary HMC5883L bridge plugged in at the same path, in the
// same unit: the lines named no chip, so the session of them (chip hmc5883l by default) stops at
// the first frame, as the reverse swap stops at the first line, with the lines only.
TEST(DaemonUnits, ABinaryBridgeAfterAMotionCalSketchStopsTheSessionWithTheLinesOnly) {
  LinkedTty tty("magcal-text-then-binary");
  DaemonProcess daemon(daemon_config(tty));
  start_healthy(daemon);
  ASSERT_TRUE(wait_until([&] { return connected(daemon); }, 10s)) << daemon.log_text();
  const auto first = daemon.post("/start");
  ASSERT_EQ(first.status, 201) << first.body;
  const std::string id = first.json()["id"];
  tty.pty().write(raw_lines(100));
  ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == 100; }, 10s));
  EXPECT_EQ(daemon.status()["session"]["chip_source"], "default");

  ASSERT_NO_FATAL_FAILURE(swap(tty, daemon));
  magcal::sim::SimOptions hmc;
  hmc.seed = 7;
  hmc.rate_hz = 0;
  Bridge bridge(hmc);
  bridge.send(tty.pty(), 100);
  ASSERT_TRUE(wait_until([&] { return daemon.status()["session"]["state"] == "stopped"; }, 10s))
      << daemon.log_text();
  const json session = daemon.get("/sessions/" + id).json();
  EXPECT_EQ(session["stop_reason"], "chip_changed") << session.dump();
  EXPECT_EQ(session["samples"], 100) << "no frame among the MotionCal lines";
  EXPECT_EQ(session["chip_source"], "default");
  EXPECT_NE(daemon.log_text().find("samples of hmc5883l arrived after 100 text lines, which name "
                                   "no chip; stopped so they are not mixed"),
            std::string::npos)
      << daemon.log_text();
  // Every row the lines' own x, 10.0..10.6 uT; a frame's would be on the simulator's 48 uT.
  std::istringstream rows(daemon.get("/sessions/" + id + "/samples").body);
  std::string row;
  int lines = 0;
  while (std::getline(rows, row)) {
    if (row.empty() || row[0] == '#' || row[0] == 'x') continue;
    const double x = std::stod(row);
    EXPECT_TRUE(x >= 10.0 && x <= 10.6) << row;
    ++lines;
  }
  EXPECT_EQ(lines, 100);

  const auto second = daemon.post("/start");
  ASSERT_EQ(second.status, 201) << second.body;
  bridge.send(tty.pty(), 50);
  ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == 50; }, 10s));
  EXPECT_EQ(daemon.status()["session"]["chip_source"], "device");
  EXPECT_EQ(daemon.status()["session"]["state"], "collecting");
}

// Under --units counts nothing converts a frame: counts at two gains are two scales on one
// ellipsoid's place. A gain change on the connection, and a bridge replugged and back at another
// gain, each stop the session with its first gain's samples only, and the log says so truly.
TEST(DaemonUnits, InCountsAGainChangeStopsTheSessionWithItsFirstGainsSamplesOnly) {
  LinkedTty tty("magcal-counts-gain");
  DaemonConfig config = daemon_config(tty);
  config.args.insert(config.args.end(), {"--units", "counts"});
  DaemonProcess daemon(config);
  start_healthy(daemon);
  ASSERT_TRUE(wait_until([&] { return connected(daemon); }, 10s)) << daemon.log_text();

  // No replug: gain 5, then gain 1 (the bridge reset).
  const auto first = daemon.post("/start");
  ASSERT_EQ(first.status, 201) << first.body;
  const std::string id = first.json()["id"];
  tty.pty().write(frames(5, 600, 11));
  ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == 600; }, 20s));
  tty.pty().write(frames(1, 100, 12));
  ASSERT_TRUE(wait_until([&] { return daemon.status()["session"]["state"] == "stopped"; }, 10s))
      << daemon.log_text();
  json session = daemon.status()["session"];
  EXPECT_EQ(session["stop_reason"], "gain_changed") << session.dump();
  EXPECT_EQ(session["samples"], 600) << "no gain-1 count among the gain-5 ones";
  const std::string log = daemon.log_text();
  EXPECT_NE(log.find("gain code 5 -> 1 (counts are not converted: a session collecting stops"),
            std::string::npos)
      << log;
  EXPECT_EQ(log.find("converted by their own gain"), std::string::npos) << log;
  EXPECT_NE(log.find("frames at gain code 1 arrived after 600 in counts at gain code 5"),
            std::string::npos)
      << log;
  // The session's fit is one gain's: the simulator's field in gain-5 counts.
  const auto truth =
      magcal::sim::true_calibration({}, magcal::protocol::Chip::hmc5883l, 5, magcal::Unit::counts);
  const auto fitted = daemon.post("/fit", R"({"model": "full"})");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  EXPECT_EQ(fitted.json()["session_id"], id);
  EXPECT_NEAR(fitted.json()["calibration"]["field_radius"].get<double>(), truth.field_radius,
              0.01 * truth.field_radius);

  // A replug: the bridge comes back at its start-up gain 1 while the session is at 5.
  ASSERT_EQ(daemon.post("/start").status, 201);
  tty.pty().write(frames(5, 300, 13));
  ASSERT_TRUE(wait_until([&] { return session_samples(daemon) == 300; }, 20s));
  ASSERT_NO_FATAL_FAILURE(swap(tty, daemon));
  tty.pty().write(frames(1, 100, 14));
  ASSERT_TRUE(wait_until([&] { return daemon.status()["session"]["state"] == "stopped"; }, 10s))
      << daemon.log_text();
  session = daemon.status()["session"];
  EXPECT_EQ(session["stop_reason"], "gain_changed") << session.dump();
  EXPECT_EQ(session["samples"], 300);
  EXPECT_EQ(session["gain_code"], 5) << "the gain its samples were taken at";
  // Each connection's first frame says its gain once, the replugged one's after the unplug.
  const std::string replugged = daemon.log_text();
  const std::string first_gain = "device " + tty.path().string() + ": frames at gain code ";
  const auto unplugged = replugged.find(" disconnected: ");
  ASSERT_NE(unplugged, std::string::npos) << replugged;
  EXPECT_NE(replugged.rfind(first_gain + "5 (hmc5883l, ±4.7 Ga)\n", unplugged), std::string::npos)
      << replugged;
  const auto back = replugged.find(first_gain + "1 (hmc5883l, ±1.3 Ga)\n", unplugged);
  EXPECT_NE(back, std::string::npos) << replugged;
  EXPECT_EQ(replugged.find(first_gain, back + 1), std::string::npos) << replugged;
  EXPECT_EQ(replugged.find(first_gain), replugged.rfind(first_gain, unplugged)) << replugged;
}

// A counts session's gain is kept in its session.json: killed (-9) while it collects, magcald
// comes back with the session stopped (daemon_restart) and still saying the gain its samples
// were taken at, and the bridge back at another gain starts a session of that gain beside it.
TEST(DaemonUnits, ACountsSessionKeepsItsGainAcrossAKillNine) {
  LinkedTty tty("magcal-counts-gain-kill");
  TempDir state("magcal-counts-gain-state");
  DaemonConfig config = daemon_config(tty);
  config.args.insert(config.args.end(), {"--units", "counts"});
  config.state_dir = state.path();
  auto daemon = std::make_unique<DaemonProcess>(config);
  start_healthy(*daemon);
  ASSERT_TRUE(wait_until([&] { return connected(*daemon); }, 10s)) << daemon->log_text();
  const auto started = daemon->post("/start");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  EXPECT_TRUE(started.json()["gain_code"].is_null()) << "no frame yet: " << started.body;
  tty.pty().write(frames(5, 300, 21));
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 300; }, 20s));
  EXPECT_EQ(daemon->get("/sessions/" + id).json()["gain_code"], 5);
  const auto file = state.path() / "sessions" / id / "session.json";
  const auto saved_gain = [&] {
    const json saved = json::parse(read_text(file), nullptr, false);
    return saved.is_object() ? saved.value("gain_code", json()) : json();
  };
  ASSERT_TRUE(wait_until([&] { return saved_gain() == 5; }, 10s)) << read_text(file);
  daemon->kill9();

  // A pty keeps a killed holder's TIOCEXCL: the bridge is replugged, back at its start-up gain.
  tty.unplug();
  tty.plug();
  daemon = std::make_unique<DaemonProcess>(config);
  start_healthy(*daemon);
  const json recovered = daemon->get("/sessions/" + id).json();
  EXPECT_EQ(recovered["stop_reason"], "daemon_restart") << recovered.dump();
  EXPECT_EQ(recovered["samples"], 300) << recovered.dump();
  EXPECT_EQ(recovered["gain_code"], 5) << recovered.dump();
  ASSERT_TRUE(wait_until([&] { return connected(*daemon); }, 10s)) << daemon->log_text();
  const auto next = daemon->post("/start");
  ASSERT_EQ(next.status, 201) << next.body;
  tty.pty().write(frames(1, 100, 22));
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 100; }, 20s));
  EXPECT_EQ(daemon->status()["session"]["gain_code"], 1);
  EXPECT_EQ(daemon->get("/sessions/" + id).json()["gain_code"], 5);
  // Written back as recovered (stopped), the file still says it.
  ASSERT_TRUE(wait_until(
      [&] { return read_text(file).find("\"daemon_restart\"") != std::string::npos; }, 10s))
      << read_text(file);
  EXPECT_EQ(saved_gain(), 5) << read_text(file);
}

// In uT each frame is converted by its own gain: the same change stops nothing, and the
// session's gain_code says it is of no one gain.
TEST(DaemonUnits, InMicroteslaAGainChangeKeepsTheSessionCollecting) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path());
  ASSERT_EQ(daemon->post("/start").status, 201);
  pty.write(frames(5, 100, 15));
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 100; }, 20s));
  EXPECT_EQ(daemon->status()["session"]["gain_code"], 5);
  pty.write(frames(1, 100, 16));
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 200; }, 20s));
  EXPECT_EQ(daemon->status()["session"]["state"], "collecting");
  // Its samples are of two gains, each converted by its own: the session is of no one gain.
  EXPECT_TRUE(daemon->status()["session"]["gain_code"].is_null()) << daemon->status().dump();
  EXPECT_NE(daemon->log_text().find("gain code 5 -> 1 (samples converted by their own gain)"),
            std::string::npos)
      << daemon->log_text();
}

namespace {

// A session of 500 frames at `gain_code`, stopped; its id.
std::string collect_at_gain(DaemonProcess& daemon, PtyPair& pty, std::uint8_t gain_code,
                            std::uint64_t seed) {
  const auto started = daemon.post("/start");
  EXPECT_EQ(started.status, 201) << started.body;
  pty.write(frames(gain_code, 500, seed));
  EXPECT_TRUE(wait_until([&] { return session_samples(daemon) == 500; }, 20s)) << daemon.log_text();
  EXPECT_EQ(daemon.post("/stop").status, 200);
  return started.json().value("id", std::string());
}

}  // namespace

// A calibration in counts holds K and b in counts of its gain: a prior or a verification of it
// on counts of another gain is refused with both gains named and what to do, also when the two
// are only 1.33 times apart (gain codes 1 and 2: 1090 and 820 LSB/G), which no field check
// catches; on counts of its own gain it is taken as before.
TEST(DaemonUnits, InCountsACalibrationOfAnotherGainIsRefusedAsAPriorAndForAVerification) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {"--units", "counts"});
  const std::string at_gain1 = collect_at_gain(*daemon, pty, 1, 41);
  const auto fitted = daemon->post("/fit", R"({"model": "full"})");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  EXPECT_EQ(fitted.json()["units"], "counts");
  EXPECT_EQ(fitted.json()["gain_code"], 1) << "the gain it was fitted at";
  EXPECT_EQ(daemon->get("/result").json()["gain_code"], 1) << "stored with it";

  const std::string at_gain2 = collect_at_gain(*daemon, pty, 2, 42);
  ASSERT_EQ(daemon->get("/sessions/" + at_gain2).json()["gain_code"], 2);
  const std::string named =
      "fitted in counts at gain code 1 of the hmc5883l (±1.3 Ga, 1090 "
      "LSB/G) and the samples of session " +
      at_gain2 + " are at gain code 2 (±1.9 Ga, 820 LSB/G)";
  const std::string back =
      "set the bridge back to gain code 1 (POST /device/config "
      "{\"range\": 1}) and collect a new session";
  const auto prior = daemon->post("/fit", R"({"prior": ")" + at_gain1 + R"("})");
  ASSERT_EQ(prior.status, 422) << prior.body;
  EXPECT_EQ(prior.json()["error"]["code"], "PRIOR_GAIN");
  const std::string prior_message = prior.json()["error"]["message"];
  EXPECT_NE(prior_message.find("the prior (session " + at_gain1 + "'s fit) was " + named),
            std::string::npos)
      << prior_message;
  EXPECT_NE(prior_message.find("reads 0.752 times the counts"), std::string::npos) << prior_message;
  EXPECT_NE(prior_message.find("fit them without \"prior\", or " + back), std::string::npos)
      << prior_message;
  // "latest" names the same fit: the newest session has none of its own.
  EXPECT_EQ(daemon->post("/fit", R"({"prior": "latest"})").json()["error"]["code"], "PRIOR_GAIN");
  EXPECT_EQ(daemon->get("/result").status, 404) << "a refused fit stores nothing";

  const auto verified = daemon->post("/verify", R"({"calibration": ")" + at_gain1 + R"("})");
  ASSERT_EQ(verified.status, 422) << verified.body;
  EXPECT_EQ(verified.json()["error"]["code"], "GAIN_MISMATCH");
  const std::string verify_message = verified.json()["error"]["message"];
  EXPECT_NE(verify_message.find("the calibration was " + named), std::string::npos)
      << verify_message;
  EXPECT_NE(verify_message.find("verify them with a calibration fitted at gain code 2, or " + back),
            std::string::npos)
      << verify_message;
  // magcal verify --daemon says the daemon's refusal, exit 1 as for its other refusals.
  const std::string url = "http://127.0.0.1:" + std::to_string(daemon->port());
  const TempDir scratch("magcal-counts-gain-verify");
  const auto remote =
      run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", at_gain1}, scratch.path());
  EXPECT_EQ(remote.exit_code, 1) << remote.err;
  EXPECT_NE(remote.err.find("cannot verify: GAIN_MISMATCH: the calibration was " + named),
            std::string::npos)
      << remote.err;
  EXPECT_EQ(daemon->get("/results").json()["results"].size(), 1u) << "the fit only";

  // Its own gain's counts take it, as a prior and to verify, also an older session of it.
  const std::string again = collect_at_gain(*daemon, pty, 1, 43);
  const auto refit = daemon->post("/fit", R"({"prior": ")" + at_gain1 + R"("})");
  ASSERT_EQ(refit.status, 200) << refit.body;
  EXPECT_EQ(refit.json()["prior"]["session_id"], at_gain1);
  EXPECT_EQ(refit.json()["gain_code"], 1);
  EXPECT_EQ(refit.json()["quality"]["verdict"], "good") << refit.json()["quality"].dump();
  EXPECT_EQ(daemon->post("/verify", R"({"calibration": ")" + at_gain1 + R"("})").status, 200);
  const auto older = daemon->post(
      "/verify", R"({"calibration": ")" + at_gain1 + R"(", "session": ")" + at_gain2 + R"("})");
  EXPECT_EQ(older.json()["error"]["code"], "GAIN_MISMATCH") << older.body;
  EXPECT_EQ(daemon
                ->post("/verify",
                       R"({"calibration": ")" + again + R"(", "session": ")" + at_gain1 + R"("})")
                .status,
            200);
}

// A fit stored without a gain (by a magcald that did not record it) names none: a prior of it
// on counts of any gain is taken as before, nothing new said.
TEST(DaemonUnits, ACountsFitOfNoKnownGainIsTakenAsAPriorAtAnyGain) {
  PtyPair pty;
  TempDir state("magcal-counts-gain-unknown");
  auto daemon = daemon_on(pty.slave_path(), {"--units", "counts"}, state.path());
  const std::string at_gain1 = collect_at_gain(*daemon, pty, 1, 51);
  ASSERT_EQ(daemon->post("/fit", R"({"model": "full"})").status, 200);
  daemon->send_signal(SIGTERM);
  ASSERT_TRUE(daemon->wait_exit(10s)) << daemon->log_text();
  const auto file = state.path() / "sessions" / at_gain1 / "result.json";
  json stored = json::parse(read_text(file));
  ASSERT_EQ(stored["result"].value("gain_code", json()), 1) << stored.dump();
  stored["result"].erase("gain_code");
  write_text(file, stored.dump(2) + "\n");
  daemon = daemon_on(pty.slave_path(), {"--units", "counts"}, state.path());

  const std::string at_gain2 = collect_at_gain(*daemon, pty, 2, 52);
  const auto prior = daemon->post("/fit", R"({"prior": ")" + at_gain1 + R"("})");
  ASSERT_EQ(prior.status, 200) << prior.body;
  EXPECT_EQ(prior.json()["gain_code"], 2) << "this fit's own gain";
  EXPECT_EQ(prior.body.find("gain code"), std::string::npos) << prior.body;
  EXPECT_EQ(daemon->post("/verify", R"({"calibration": ")" + at_gain1 + R"("})").status, 200);
}

// In uT each frame is converted by its own gain: a prior fitted at one gain applies to samples
// taken at another (1090 and 820 LSB/G: the simulator's noise is counts', so 1.33 times the
// prior's in uT, under the prior's noise test's 1.5), and a physical unit's result names no gain.
TEST(DaemonUnits, InMicroteslaAPriorOfAnotherGainIsTaken) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path());
  const std::string at_gain1 = collect_at_gain(*daemon, pty, 1, 61);
  const auto fitted = daemon->post("/fit", R"({"model": "full"})");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  EXPECT_FALSE(fitted.json().contains("gain_code")) << fitted.body;
  const std::string at_gain2 = collect_at_gain(*daemon, pty, 2, 62);
  ASSERT_EQ(daemon->get("/sessions/" + at_gain2).json()["gain_code"], 2);
  const auto prior = daemon->post("/fit", R"({"prior": ")" + at_gain1 + R"("})");
  ASSERT_EQ(prior.status, 200) << prior.body;
  EXPECT_EQ(prior.json()["units"], "uT");
  EXPECT_EQ(prior.json()["quality"]["verdict"], "good") << prior.json()["quality"].dump();
  const auto truth = truth_ut();
  EXPECT_NEAR(prior.json()["calibration"]["field_radius"].get<double>(), truth.field_radius,
              0.02 * truth.field_radius);
  const auto verified = daemon->post("/verify", R"({"calibration": ")" + at_gain1 + R"("})");
  ASSERT_EQ(verified.status, 200) << verified.body;
  EXPECT_FALSE(verified.json().contains("field_mismatch")) << verified.body;
}
