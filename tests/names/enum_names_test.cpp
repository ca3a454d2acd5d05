// Every enum spelled through an enum_names.hpp table: each value prints a name that parses
// back to it, the aliases parse, and a spelling of no row is refused.
#include <gtest/gtest.h>

#include <sstream>
#include <string>
#include <vector>

#include "magcal/chip_source.hpp"
#include "magcal/enum_names.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/protocol/decoder.hpp"
#include "magcal/report/report.hpp"
#include "options.hpp"

namespace {

namespace fit = magcal::fit;
namespace protocol = magcal::protocol;
namespace report = magcal::report;
using magcal::daemon::LogLevel;

enum class Colour { red, green, blue };
constexpr magcal::EnumName<Colour> kColourNames[] = {
    {Colour::red, "red"}, {Colour::green, "green"}, {Colour::green, "verde"}};

TEST(EnumNames, TheFirstRowPrintsLaterRowsAreAliasesAndAMissingValueGetsTheFallback) {
  EXPECT_STREQ(magcal::name_of(kColourNames, Colour::green, "?"), "green");
  EXPECT_EQ(magcal::parse_name(kColourNames, "verde"), Colour::green);
  EXPECT_STREQ(magcal::name_of(kColourNames, Colour::blue, "?"), "?");
  EXPECT_FALSE(magcal::parse_name(kColourNames, "Red").has_value());  // exact spelling only
  EXPECT_FALSE(magcal::parse_name(kColourNames, "").has_value());
}

TEST(EnumNames, EveryValuePrintsANameThatParsesBackToIt) {
  for (auto v : {protocol::Format::binary, protocol::Format::ascii, protocol::Format::motioncal,
                 protocol::Format::automatic})
    EXPECT_EQ(protocol::parse_format(protocol::to_string(v)), v) << protocol::to_string(v);
  for (auto v : {protocol::Chip::hmc5883l, protocol::Chip::qmc5883l})
    EXPECT_EQ(protocol::parse_chip(protocol::to_string(v)), v) << protocol::to_string(v);
  for (auto v : {fit::Model::offset, fit::Model::diagonal, fit::Model::full, fit::Model::automatic})
    EXPECT_EQ(fit::parse_model(fit::to_string(v)), v) << fit::to_string(v);
  for (auto v : {magcal::ChipSource::device, magcal::ChipSource::configured,
                 magcal::ChipSource::unrecorded, magcal::ChipSource::fallback})
    EXPECT_EQ(magcal::parse_chip_source(to_string(v)), v) << to_string(v);
  for (auto v : {fit::Form::symmetric, fit::Form::upper})
    EXPECT_EQ(fit::parse_form(fit::to_string(v)), v) << fit::to_string(v);
  for (auto v : {report::ExportFormat::json, report::ExportFormat::c,
                 report::ExportFormat::ardupilot, report::ExportFormat::px4})
    EXPECT_EQ(report::parse_export_format(report::to_string(v)), v) << report::to_string(v);
  for (auto v :
       {LogLevel::error, LogLevel::warning, LogLevel::notice, LogLevel::info, LogLevel::debug}) {
    const auto o = magcal::daemon::parse_options({"--log-level", to_string(v)});
    EXPECT_EQ(o.log_level, v) << to_string(v);
  }
  EXPECT_STREQ(fit::to_string(fit::Verdict::marginal), "marginal");
}

TEST(EnumNames, TheAliasesStillParseAndPrintAsTheirValue) {
  EXPECT_EQ(protocol::parse_format("automatic"), protocol::Format::automatic);
  EXPECT_STREQ(protocol::to_string(protocol::Format::automatic), "auto");
  EXPECT_EQ(protocol::parse_chip("qmc5883"), protocol::Chip::qmc5883l);
  EXPECT_EQ(protocol::parse_chip("hmc5883"), protocol::Chip::hmc5883l);
  EXPECT_EQ(fit::parse_model("automatic"), fit::Model::automatic);
  EXPECT_STREQ(fit::to_string(fit::Model::automatic), "auto");
  EXPECT_FALSE(protocol::parse_format("nmea").has_value());
  EXPECT_FALSE(fit::parse_model("quadric").has_value());
  EXPECT_FALSE(report::parse_export_format("xml").has_value());
}

TEST(EnumNames, ErrorsListThePrintedSpellingsWithoutAliasesOrWhatIsExcepted) {
  EXPECT_EQ(magcal::spellings(kColourNames), "red, green");
  EXPECT_EQ(magcal::spellings(kColourNames, {Colour::red}), "green");
  EXPECT_EQ(fit::model_names(), "auto, offset, diagonal, full");
  EXPECT_EQ(fit::form_names(), "symmetric, upper");
  EXPECT_EQ(protocol::format_names(), "binary, ascii, motioncal, auto");
  EXPECT_EQ(protocol::format_names({protocol::Format::automatic}), "binary, ascii, motioncal");
  EXPECT_EQ(protocol::chip_names(), "hmc5883l, qmc5883l");
  EXPECT_EQ(report::export_format_names({report::ExportFormat::json}), "c, ardupilot, px4");
  EXPECT_EQ(magcal::unit_names(), "counts, uT, gauss, mG");
}

// Each name an error lists is accepted by the parser whose error lists it.
TEST(EnumNames, EveryListedNameParses) {
  const auto names = [](const std::string& list) {
    std::vector<std::string> out;
    std::stringstream in(list);
    for (std::string name; std::getline(in >> std::ws, name, ',');) out.push_back(name);
    return out;
  };
  for (const auto& n : names(fit::model_names())) EXPECT_TRUE(fit::parse_model(n)) << n;
  for (const auto& n : names(fit::form_names())) EXPECT_TRUE(fit::parse_form(n)) << n;
  for (const auto& n : names(protocol::format_names())) EXPECT_TRUE(protocol::parse_format(n)) << n;
  for (const auto& n : names(protocol::chip_names())) EXPECT_TRUE(protocol::parse_chip(n)) << n;
  for (const auto& n : names(report::export_format_names()))
    EXPECT_TRUE(report::parse_export_format(n)) << n;
  for (const auto& n : names(magcal::unit_names())) {
    const auto unit = magcal::parse_unit(n);
    EXPECT_TRUE(unit && *unit != magcal::Unit::unknown) << n;
  }
}

}  // namespace
