// web/API.md against what the real daemon answers: the keys of /status, of the session object
// and the names /metrics exposes must be exactly the ones the document lists, so the contract
// the page and a rig's scripts are written to cannot drift from the code unnoticed.
//
// The document is read as it is written for people: the JSON sketches under "## Session object"
// and "## /status" (a key is a quoted string followed by ':', its object's braces give it its
// path, `a | b` alternatives and `<...>` placeholders are ignored), and every `magcal_...` name
// in backticks under "## /metrics".
#include <gtest/gtest.h>

#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <string>

#include "daemon_harness.hpp"
#include "markdown.hpp"

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using magcal::testing::DaemonConfig;
using magcal::testing::DaemonProcess;
using magcal::testing::json_sketch;
using magcal::testing::section;
using magcal::testing::sketch_keys;
using magcal::testing::wait_until;
using nlohmann::json;

namespace {

using Keys = std::set<std::string>;

std::string api_md() {
  std::ifstream in(MAGCAL_API_MD);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// Dotted key paths of a real reply; the keys in `opaque` are leaves (documented elsewhere).
void collect_keys(const json& object, const std::string& prefix, const Keys& opaque, Keys& keys) {
  for (const auto& [key, value] : object.items()) {
    const std::string path = prefix + key;
    keys.insert(path);
    if (value.is_object() && opaque.count(path) == 0) collect_keys(value, path + ".", opaque, keys);
  }
}

Keys metric_names_documented(const std::string& text) {
  Keys names;
  const std::regex name("`(magcal_[a-z0-9_]+)");
  for (std::sregex_iterator it(text.begin(), text.end(), name), end; it != end; ++it)
    names.insert((*it)[1]);
  return names;
}

Keys metric_names_exposed(const std::string& metrics) {
  Keys names;
  std::istringstream lines(metrics);
  for (std::string line; std::getline(lines, line);) {
    if (line.empty() || line[0] == '#') continue;
    names.insert(line.substr(0, line.find_first_of("{ ")));
  }
  return names;
}

// "in the code only: ...; in API.md only: ..." for a failure message.
std::string difference(const Keys& code, const Keys& doc) {
  std::string code_only, doc_only;
  for (const auto& key : code)
    if (doc.count(key) == 0) code_only += " " + key;
  for (const auto& key : doc)
    if (code.count(key) == 0) doc_only += " " + key;
  return "in the daemon's reply only:" + code_only + "\nin web/API.md only:" + doc_only;
}

// A daemon on the simulator, with a hook (so its metrics show), one fitted session and a
// self-test, so that every optional part of /status is an object rather than null.
class ApiDoc : public ::testing::Test {
 protected:
  void SetUp() override {
    DaemonConfig config;
    config.args = {"--device", "sim", "--on-result", "/bin/true"};
    daemon_ = std::make_unique<DaemonProcess>(config);
    daemon_->start();
    ASSERT_TRUE(daemon_->wait_healthy()) << daemon_->log_text();
    ASSERT_EQ(daemon_->post("/start").status, 201) << daemon_->log_text();
    ASSERT_TRUE(wait_until(
        [&] {
          const json status = daemon_->status();
          return status.is_object() && status["session"].is_object() &&
                 status["session"]["samples"].get<std::uint64_t>() >= 600;
        },
        30s))
        << daemon_->log_text();
    ASSERT_EQ(daemon_->post("/stop").status, 200);
    const auto fit = daemon_->post("/fit");
    ASSERT_EQ(fit.status, 200) << fit.body;
    const auto self_test = daemon_->post("/selftest");
    ASSERT_EQ(self_test.status, 200) << self_test.body;
  }

  std::unique_ptr<DaemonProcess> daemon_;
};

TEST_F(ApiDoc, StatusKeysAreExactlyTheDocumentedOnes) {
  const Keys documented = sketch_keys(json_sketch(section(api_md(), "## /status")));
  ASSERT_GT(documented.size(), 10u) << "the /status sketch was not found in web/API.md";
  const json status = daemon_->status();
  ASSERT_TRUE(status["latest_result"].is_object());
  Keys produced;
  collect_keys(status, "", {"session", "live_fit"}, produced);
  EXPECT_EQ(produced, documented) << difference(produced, documented);
}

// live_fit has its own sketch under /status; its calibration, verification, coverage and quality
// are the result's (checked as leaves here), the rest is its own.
TEST_F(ApiDoc, LiveFitKeysAreExactlyTheDocumentedOnes) {
  const std::string status_text = section(api_md(), "## /status");
  const auto intro = status_text.find("`live_fit` is the daemon's own fit");
  ASSERT_NE(intro, std::string::npos) << "the live_fit paragraph was not found in web/API.md";
  const Keys opaque = {"calibration", "verification", "coverage", "quality"};
  Keys documented;
  for (const auto& key : sketch_keys(json_sketch(status_text.substr(intro)))) {
    const auto dot = key.find('.');
    if (dot == std::string::npos || opaque.count(key.substr(0, dot)) == 0) documented.insert(key);
  }
  ASSERT_TRUE(
      wait_until([&] { return daemon_->status()["live_fit"].contains("calibration"); }, 30s))
      << daemon_->status()["live_fit"].dump();
  const json live = daemon_->status()["live_fit"];
  Keys produced;
  collect_keys(live, "", opaque, produced);
  EXPECT_EQ(produced, documented) << difference(produced, documented);
}

TEST_F(ApiDoc, SessionObjectKeysAreExactlyTheDocumentedOnes) {
  Keys documented = sketch_keys(json_sketch(section(api_md(), "## Session object")));
  ASSERT_GT(documented.size(), 5u) << "the session sketch was not found in web/API.md";
  // The bridge here is the simulator, whose `usb` is null: the USB identity's own keys are
  // checked against a faked sysfs (tests/rig/device_identity_test.cpp), not here.
  std::erase_if(documented,
                [](const std::string& key) { return key.rfind("bridge.usb.", 0) == 0; });
  const json status = daemon_->status();
  ASSERT_TRUE(status["session"].is_object());
  Keys produced;
  collect_keys(status["session"], "", {}, produced);
  EXPECT_EQ(produced, documented) << difference(produced, documented);
  // /sessions/{id} and /sessions list the same object.
  const std::string id = status["session"]["id"];
  Keys from_session;
  collect_keys(daemon_->get("/sessions/" + id).json(), "", {}, from_session);
  EXPECT_EQ(from_session, documented) << difference(from_session, documented);
}

TEST_F(ApiDoc, MetricNamesAreExactlyTheDocumentedOnes) {
  const Keys documented = metric_names_documented(section(api_md(), "## /metrics"));
  const auto reply = daemon_->get("/metrics");
  ASSERT_EQ(reply.status, 200);
  const Keys exposed = metric_names_exposed(reply.body);
  ASSERT_GT(exposed.size(), 20u) << reply.body;
  EXPECT_EQ(exposed, documented) << difference(exposed, documented);
}

}  // namespace
