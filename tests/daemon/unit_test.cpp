// magcald's pieces without a process: the config parser, the state-dir files and SessionStore's
// reload of what a crash leaves behind. Real files in a temp dir.
#include <gtest/gtest.h>
#include <algorithm>

#include <fcntl.h>
#include <poll.h>
#include <sys/stat.h>
#include <unistd.h>
#include "daemon_harness.hpp"
#include "help_text.hpp"
#include "linked_tty.hpp"
#include "markdown.hpp"
#include "old_session_files.hpp"
#include "pty_commands.hpp"
#include "temp_dir.hpp"
#include "text_files.hpp"

#include <atomic>
#include <chrono>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <future>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>

#include "api_errors.hpp"
#include "counts_gain.hpp"
#include "daemon_service.hpp"
#include "device_reader.hpp"
#include "device_routes.hpp"
#include "live_fit.hpp"
#include "log.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/protocol/command.hpp"
#include "options.hpp"
#include "sample_chunks.hpp"
#include "samples_reader.hpp"
#include "session.hpp"
#include "session_files.hpp"
#include "session_store.hpp"
#include "sim_bridge.hpp"  // daemon/src's SimBridge: magcald_core's include dir is searched first
#include "state_dir.hpp"
#include "storage.hpp"
#include "utc_time.hpp"

namespace fs = std::filesystem;
using magcal::testing::TempDir;
using magcal::testing::words_of;
using magcal::testing::write_text;
using namespace magcal::daemon;

namespace {

std::string read_text(const fs::path& path) {
  return storage::read_small_file(path).value_or("");
}

std::vector<magcal::protocol::Sample> ring(int count, double radius = 200) {
  std::vector<magcal::protocol::Sample> samples;
  for (int i = 0; i < count; ++i) {
    // A spiral over the whole sphere, so coverage and a sphere fit have something to see.
    const double z = -1 + 2 * (i + 0.5) / count;
    const double phi = i * 2.399963;  // golden angle, rad
    const double r = std::sqrt(1 - z * z);
    samples.push_back({radius * r * std::cos(phi) - 60, radius * r * std::sin(phi) - 200,
                       radius * z - 40, std::nullopt, std::nullopt, std::nullopt});
  }
  return samples;
}

}  // namespace

TEST(Options, DefaultsAreTheDocumentedOnes) {
  const Options o = parse_options({});
  EXPECT_EQ(o.device, "sim");
  EXPECT_EQ(o.baud, 115200);
  EXPECT_EQ(o.listen_host, "127.0.0.1");
  EXPECT_EQ(o.listen_port, 8750);
  EXPECT_EQ(o.state_dir, "/var/lib/magcal");
  EXPECT_EQ(o.reconnect_max.count(), 2000);
  EXPECT_EQ(o.stale_after.count(), 2000);
}

TEST(Options, FlagsInBothSpellings) {
  const Options o = parse_options({"--device", "/dev/ttyUSB0", "--baud=57600", "--listen",
                                   "[::1]:9000", "--stale-after", "0.5", "--format", "ascii"});
  EXPECT_EQ(o.device, "/dev/ttyUSB0");
  EXPECT_EQ(o.baud, 57600);
  EXPECT_EQ(o.listen_host, "::1");
  EXPECT_EQ(o.listen_port, 9000);
  EXPECT_EQ(o.stale_after.count(), 500);
  EXPECT_EQ(o.format, magcal::protocol::Format::ascii);
}

TEST(Options, BadFlagsAreNamed) {
  auto message = [](std::vector<std::string> args) {
    try {
      parse_options(args);
    } catch (const OptionsError& error) {
      return std::string(error.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message({"--bogus", "1"}).find("unknown option '--bogus'"), std::string::npos);
  EXPECT_NE(message({"--baud", "12345"}).find("standard baud rate"), std::string::npos);
  // The message lists the rates the parser takes, each of them (500000 and 576000 too).
  const std::string bauds = message({"--baud", "7"});
  const std::string listed = bauds.substr(bauds.find(": ", bauds.find("baud rate")) + 2);
  std::istringstream rates(listed);
  int count = 0;
  for (std::string rate; std::getline(rates, rate, ',');) {
    if (rate.front() == ' ') rate.erase(0, 1);
    EXPECT_EQ(parse_options({"--baud", rate}).baud, std::stoi(rate)) << rate;
    ++count;
  }
  EXPECT_EQ(count, 14) << bauds;
  EXPECT_NE(listed.find("500000, 576000"), std::string::npos) << bauds;
  EXPECT_NE(message({"--listen", "nohost"}).find("HOST:PORT"), std::string::npos);
  EXPECT_NE(message({"--stale-after", "nan"}).find("stale-after"), std::string::npos);
  EXPECT_NE(message({"--device"}).find("needs a value"), std::string::npos);
  // A forgotten value is said as such, not as an unexpected 'X' after --state-dir was taken.
  EXPECT_EQ(message({"--device", "--state-dir", "X"}),
            "--device needs a value (PATH|sim[:k=v,...]), not the option '--state-dir' (a value "
            "beginning with -- is given as --device=VALUE)");
}

TEST(Options, ConfigFileAppliesAndFlagsOverride) {
  const TempDir dir("magcald-unit");
  const fs::path file = dir.path() / "magcald.conf";
  write_text(file,
             "# comment\n\ndevice = /dev/ttyACM0  # trailing comment\nbaud = 9600\n"
             "chip = qmc5883l\nlisten = 0.0.0.0:8000\n");
  const Options o = parse_options({"--config", file.string(), "--baud", "230400"});
  EXPECT_EQ(o.device, "/dev/ttyACM0");
  EXPECT_EQ(o.baud, 230400);  // the flag wins
  EXPECT_EQ(o.chip, magcal::protocol::Chip::qmc5883l);
  EXPECT_EQ(o.listen_host, "0.0.0.0");
}

TEST(Options, ConfigFileValuesMayBeQuoted) {
  const TempDir dir("magcald-unit");
  const fs::path file = dir.path() / "quoted.conf";
  write_text(file,
             "device = \"/dev/serial/by-id/usb-FTDI x#1\"  # a path with a blank and a '#'\n"
             "units = 'gauss'\nchip = \"qmc5883l\"\n");
  const Options o = parse_options({"--config", file.string()});
  EXPECT_EQ(o.device, "/dev/serial/by-id/usb-FTDI x#1");
  EXPECT_EQ(o.units, magcal::Unit::gauss);
  EXPECT_EQ(o.chip, magcal::protocol::Chip::qmc5883l);
  // A quote inside a plain value is text, and its '#' still starts a comment.
  write_text(file, "state-dir = /srv/bob's   # the bench's dir\n");
  EXPECT_EQ(parse_options({"--config", file.string()}).state_dir, "/srv/bob's");
  // Text after a quoted value's closing quote is part of no value: an error, not a new value.
  write_text(file, "device = \"sim\" extra\n");
  EXPECT_THROW(parse_options({"--config", file.string()}), OptionsError);
  // A quote that does not close is named, not read as part of a device's path.
  write_text(file, "baud = 9600\ndevice = \"sim\n");
  try {
    parse_options({"--config", file.string()});
    ADD_FAILURE() << "an unclosed quote was accepted";
  } catch (const OptionsError& error) {
    EXPECT_NE(std::string(error.what()).find(":2: value \"sim has no closing \""),
              std::string::npos)
        << error.what();
  }
}

TEST(Options, ConfigFileMayStartWithAUtf8ByteOrderMark) {
  const TempDir dir("magcald-unit");
  const fs::path file = dir.path() / "bom.conf";
  write_text(file,
             "\xEF\xBB\xBF"
             "baud = 9600\nchip = qmc5883l\n");
  const Options o = parse_options({"--config", file.string()});
  EXPECT_EQ(o.baud, 9600);  // the first key, right after the mark
  EXPECT_EQ(o.chip, magcal::protocol::Chip::qmc5883l);
  // Only a leading mark: one inside a line is still part of it.
  write_text(file,
             "baud = 9600\n\xEF\xBB\xBF"
             "chip = qmc5883l\n");
  EXPECT_THROW(parse_options({"--config", file.string()}), OptionsError);
}

TEST(Options, ConfigFileKeySetTwiceIsRefusedWithBothLines) {
  const TempDir dir("magcald-unit");
  const fs::path file = dir.path() / "twice.conf";
  auto message = [&](const std::string& text) {
    write_text(file, text);
    try {
      parse_options({"--config", file.string()});
    } catch (const OptionsError& error) {
      return std::string(error.what());
    }
    return std::string("no error");
  };
  EXPECT_EQ(message("baud = 9600\n# comment\nchip = qmc5883l\nbaud = 230400\n"),
            file.string() + ":4: key 'baud' is set twice, on lines 1 and 4");
  EXPECT_EQ(message("[acceptance]\ncenter_max = 0.05\ncenter_max = 0.1\n"),
            file.string() + ":3: key '[acceptance] center_max' is set twice, on lines 2 and 3");
  // A key and an acceptance limit of another name are not the same key.
  EXPECT_EQ(message("baud = 9600\n[acceptance]\ncenter_max = 0.05\n"), "no error");
}

TEST(Options, ConfigFileErrorsNameFileAndLine) {
  const TempDir dir("magcald-unit");
  const fs::path file = dir.path() / "bad.conf";
  write_text(file, "device = sim\n\nbogus = 1\n");
  try {
    parse_options({"--config", file.string()});
    FAIL() << "no error";
  } catch (const OptionsError& error) {
    EXPECT_NE(std::string(error.what()).find(file.string() + ":3: unknown key 'bogus'"),
              std::string::npos)
        << error.what();
  }
  write_text(file, "baud = fast\n");
  try {
    parse_options({"--config", file.string()});
    FAIL() << "no error";
  } catch (const OptionsError& error) {
    EXPECT_NE(std::string(error.what()).find(":1: bad value 'fast' for 'baud'"), std::string::npos)
        << error.what();
  }
  write_text(file, "just words\n");
  EXPECT_THROW(parse_options({"--config", file.string()}), OptionsError);
  EXPECT_THROW(parse_options({"--config", (dir.path() / "missing.conf").string()}), OptionsError);
}

TEST(Options, TheReadmesKeysDefaultsAndOnReloadColumnAreTheOptionTables) {
  // daemon/README.md's config table: "| `key` | `default` | on reload | meaning |", "–" for a
  // key without a default.
  std::istringstream readme(read_text(MAGCAL_DAEMON_README));
  std::vector<std::string> keys;
  for (std::string line; std::getline(readme, line);) {
    if (line.rfind("| `", 0) != 0) continue;
    const auto key_end = line.find("` |");
    const std::string key = line.substr(3, key_end - 3);
    const auto on_reload = on_reload_of(key);
    if (!on_reload) continue;  // another table's row
    const auto default_start = key_end + 4;
    const auto default_end = line.find(" | ", default_start);
    const std::string default_cell = line.substr(default_start, default_end - default_start);
    const std::string default_text = default_of(key).value_or("?");
    EXPECT_EQ(default_cell, default_text.empty() ? "–" : "`" + default_text + "`") << key;
    const auto cell_start = default_end + 3;  // after the default
    const std::string cell = line.substr(cell_start, line.find(" | ", cell_start) - cell_start);
    EXPECT_EQ(cell, *on_reload == OnReload::applied ? "applied" : "restart") << key;
    keys.push_back(key);
  }
  // Every config file key of the table, each once (the README's order is its own).
  std::vector<std::string> table_keys = config_keys();
  std::sort(keys.begin(), keys.end());
  std::sort(table_keys.begin(), table_keys.end());
  EXPECT_EQ(keys, table_keys);
}

// --help lists the names tables' spellings (chips, formats, units), not a copy typed beside
// them, and each listed name is taken.
TEST(Options, HelpListsTheNamesTablesAndEachNameParses) {
  const std::string help = words_of(usage_text());
  for (const std::string& names :
       {magcal::protocol::chip_names(), magcal::protocol::format_names(), magcal::unit_names()})
    EXPECT_NE(help.find("one of " + names), std::string::npos) << names << " in " << help;
  for (const std::string chip : {"hmc5883l", "qmc5883l"})
    EXPECT_EQ(std::string(magcal::protocol::to_string(parse_options({"--chip", chip}).chip)), chip);
  std::istringstream units(magcal::unit_names());
  for (std::string unit; std::getline(units, unit, ',');) {
    if (unit.front() == ' ') unit.erase(0, 1);
    EXPECT_NO_THROW(parse_options({"--units", unit, "--input-units", unit})) << unit;
  }
}

// web/API.md names every code of magcald's error table, as `CODE`, where a route answers it.
TEST(ApiErrors, ApiMdDocumentsEveryErrorCodeOfTheTable) {
  const std::string api = read_text(MAGCAL_API_MD);
  ASSERT_FALSE(api.empty());
  for (const auto& row : kApiErrorNames)
    EXPECT_TRUE(magcal::testing::names_as_code(api, row.name))
        << row.name << " is not in web/API.md";
}

TEST(Options, AReloadNamesTheChangedKeysByWhatItDoesWithThem) {
  const Options running = parse_options({});
  Options fresh =
      parse_options({"--chip", "qmc5883l", "--log-level", "debug", "--listen", "127.0.0.1:9"});
  fresh.acceptance.coverage_min = 0.9;
  const ConfigChanges changes = config_changes(running, fresh);
  EXPECT_EQ(changes.applied, (std::vector<std::string>{"log-level", "[acceptance]"}));
  EXPECT_EQ(changes.restart, (std::vector<std::string>{"chip", "listen"}));
  EXPECT_TRUE(config_changes(running, running).applied.empty());
  EXPECT_TRUE(config_changes(running, running).restart.empty());
}

TEST(Storage, SampleLinesRoundTripExactly) {
  const TempDir dir("magcald-unit");
  const fs::path file = dir.path() / "samples.csv";
  storage::SampleLog log;
  ASSERT_FALSE(log.open(file, storage::samples_header("uT")));
  const std::vector<Eigen::Vector3d> samples = {
      {-63.16, -209.61, -38.62}, {0.1 + 0.2, 1e-300, -4096}, {1.0 / 3.0, 2.0 / 3.0, 12345678.9}};
  std::string lines;
  for (const auto& s : samples) storage::append_sample_line(lines, s);
  std::size_t written = 0;
  ASSERT_FALSE(log.write_synced(lines, written));
  EXPECT_EQ(written, lines.size());
  log.close();
  const auto loaded = storage::read_samples_csv(file);
  ASSERT_EQ(loaded.samples.size(), samples.size());
  for (std::size_t i = 0; i < samples.size(); ++i) EXPECT_EQ(loaded.samples[i], samples[i]);
  EXPECT_EQ(loaded.torn_lines, 0u);
  EXPECT_EQ(loaded.bad_lines, 0u);
}

TEST(Storage, TornLastLineIsDroppedAndCounted) {
  const TempDir dir("magcald-unit");
  const fs::path file = dir.path() / "samples.csv";
  write_text(file, "x,y,z\n1,2,3\n4,5,6\n7,8");
  const auto loaded = storage::read_samples_csv(file);
  EXPECT_EQ(loaded.samples.size(), 2u);
  EXPECT_EQ(loaded.torn_lines, 1u);
  EXPECT_EQ(loaded.bad_lines, 0u);
  write_text(file, "x,y,z\n1,2,3\nnot,a,number\n4,5,6,7\n8,9,10\n");
  const auto damaged = storage::read_samples_csv(file);
  EXPECT_EQ(damaged.samples.size(), 2u);
  EXPECT_EQ(damaged.bad_lines, 2u);
}

// session.json's count is reserved, so 1000 samples take room for 1000, not the 1024 a growing
// vector doubles to; a count beyond what the file's bytes can hold (6 a line at least) reserves
// only what they can, so a damaged count of 1e12 reads the file instead of throwing bad_alloc.
TEST(Storage, ReadingSamplesReservesTheRecordedCountNoMoreThanTheFileCanHold) {
  const TempDir dir("magcald-unit");
  const fs::path file = dir.path() / "samples.csv";
  std::string text = "x_uT,y_uT,z_uT\n";
  for (int i = 0; i < 1000; ++i) storage::append_sample_line(text, {i / 7.0, -i / 3.0, 1});
  write_text(file, text);
  const auto recorded = storage::read_samples_csv(file, 1000);
  EXPECT_EQ(recorded.samples.size(), 1000u);
  EXPECT_EQ(recorded.samples.capacity(), 1000u);
  const auto damaged = storage::read_samples_csv(file, 1'000'000'000'000);
  EXPECT_EQ(damaged.samples.size(), 1000u);
  EXPECT_LE(damaged.samples.capacity(), text.size() / 6);
  write_text(file, "x,y,z\n1,2,3\n");
  const auto tiny = storage::read_samples_csv(file, 1'000'000'000'000);
  EXPECT_EQ(tiny.samples.size(), 1u);
  EXPECT_LE(tiny.samples.capacity(), 2u);
  EXPECT_EQ(storage::read_samples_csv(dir.path() / "none.csv", 1000).samples.capacity(), 0u)
      << "no file, nothing reserved";
}

// The reader holds one 64 KiB block: lines that straddle blocks are whole, a line longer than
// a block is one malformed line (or the torn end), and a second pass reads the same lines.
TEST(Storage, SamplesReaderJudgesLinesAcrossBlocksAndRereadsTheFile) {
  const TempDir dir("magcald-unit");
  const fs::path file = dir.path() / "samples.csv";
  std::string text = "x_uT,y_uT,z_uT\n";
  std::vector<Eigen::Vector3d> samples;
  for (int i = 0; i < 20000; ++i) {  // ~0.9 MB: many block boundaries inside lines
    samples.push_back({i / 7.0, -i / 3.0, i * 1e-9});
    storage::append_sample_line(text, samples.back());
  }
  text += std::string(200'000, '1') + "\n";       // longer than a block
  text += "1,2,3\n" + std::string(150'000, '2');  // a torn end longer than a block
  write_text(file, text);
  using Line = storage::SamplesReader::Line;
  storage::SamplesReader reader(file);
  ASSERT_TRUE(reader.is_open());
  for (int pass = 0; pass < 2; ++pass) {
    SCOPED_TRACE(pass);
    Eigen::Vector3d sample;
    ASSERT_EQ(reader.next(sample), Line::header);
    for (const auto& expected : samples) {
      ASSERT_EQ(reader.next(sample), Line::sample);
      ASSERT_EQ(sample, expected);
    }
    EXPECT_EQ(reader.next(sample), Line::bad);
    EXPECT_EQ(reader.next(sample), Line::sample);
    EXPECT_EQ(sample, Eigen::Vector3d(1, 2, 3));
    EXPECT_EQ(reader.complete_bytes(), text.size() - 150'000);
    EXPECT_EQ(reader.next(sample), Line::torn);
    EXPECT_EQ(reader.next(sample), Line::end);
    ASSERT_TRUE(reader.rewind());
  }
  const auto loaded = storage::read_samples_csv(file);
  EXPECT_EQ(loaded.samples.size(), samples.size() + 1);
  EXPECT_EQ(loaded.bad_lines, 1u);
  EXPECT_EQ(loaded.torn_lines, 1u);
  EXPECT_EQ(loaded.complete_bytes, text.size() - 150'000);

  storage::SamplesReader missing(dir.path() / "none.csv");
  EXPECT_FALSE(missing.is_open());
  EXPECT_FALSE(missing.exists());
  EXPECT_FALSE(missing.error());
  storage::SamplesReader directory(dir.path());
  EXPECT_FALSE(directory.is_open());
  EXPECT_TRUE(directory.not_a_file());
  EXPECT_EQ(directory.error(), "cannot read " + dir.path().string() + ": not a regular file");
}

// Where each line begins, so a check can note where a file's rows lie, and those bytes read
// back as they are (pread), wherever next() is, and short when the file ends before them.
TEST(Storage, SamplesReaderSaysWhereEachLineBeginsAndReadsBytesWhereverItIs) {
  const TempDir dir("magcald-unit");
  const fs::path file = dir.path() / "samples.csv";
  const std::string text = "x_uT,y_uT,z_uT\n1,2,3\nbad\n4.5,6,7e-3\n8,9";
  write_text(file, text);
  using Line = storage::SamplesReader::Line;
  storage::SamplesReader reader(file);
  Eigen::Vector3d sample;
  const std::size_t starts[] = {0, 15, 21, 25};
  const Line lines[] = {Line::header, Line::sample, Line::bad, Line::sample};
  for (int i = 0; i < 4; ++i) {
    ASSERT_EQ(reader.next(sample), lines[i]) << i;
    EXPECT_EQ(reader.line_begin(), starts[i]) << i;
  }
  EXPECT_EQ(reader.complete_bytes(), 36u);
  std::string bytes = "kept ";
  EXPECT_TRUE(reader.read_at(15, 21, bytes));
  EXPECT_EQ(bytes, "kept 1,2,3\nbad\n4.5,6,7e-3\n");
  EXPECT_EQ(reader.next(sample), Line::torn) << "where next() reads is untouched";
  std::string past_end;
  EXPECT_FALSE(reader.read_at(32, 10, past_end));
  EXPECT_EQ(past_end, "e-3\n8,9") << "what the file still holds";
  EXPECT_FALSE(reader.error());
}

// What the start-up log and /status say of a samples.csv that is no file, word for word.
TEST(Storage, SamplesReaderNamesWhatIsNoFile) {
  const TempDir dir("magcald-unit");
  const fs::path fifo = dir.path() / "fifo.csv";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const fs::path loop = dir.path() / "loop.csv";
  fs::create_symlink(loop, loop);
  const fs::path below = dir.path() / "fifo.csv" / "below.csv";
  storage::SamplesReader from_fifo(fifo);  // returns at once: O_NONBLOCK
  EXPECT_FALSE(from_fifo.is_open());
  EXPECT_TRUE(from_fifo.not_a_file());
  EXPECT_EQ(from_fifo.error(), "cannot read " + fifo.string() + ": not a regular file");
  storage::SamplesReader from_loop(loop);
  EXPECT_FALSE(from_loop.is_open());
  EXPECT_TRUE(from_loop.not_a_file());
  EXPECT_EQ(from_loop.error(), "refusing to follow the symlink " + loop.string());
  // A link to a good samples file is refused as well: reads follow no symlink, as writes.
  const fs::path real = dir.path() / "real.csv";
  write_text(real, "x,y,z\n1,2,3\n");
  const fs::path link = dir.path() / "link.csv";
  fs::create_symlink(real, link);
  storage::SamplesReader from_link(link);
  EXPECT_FALSE(from_link.is_open());
  EXPECT_TRUE(from_link.not_a_file());
  EXPECT_EQ(from_link.error(), "refusing to follow the symlink " + link.string());
  EXPECT_TRUE(storage::read_state_file(link).not_a_file);
  EXPECT_FALSE(storage::read_state_file(link).text);
  storage::SamplesReader from_below(below);
  EXPECT_FALSE(from_below.exists());
  EXPECT_FALSE(from_below.error());
  Eigen::Vector3d sample;
  EXPECT_EQ(from_fifo.next(sample), storage::SamplesReader::Line::error);
  EXPECT_EQ(from_below.next(sample), storage::SamplesReader::Line::end);
}

TEST(Storage, AtomicWriteReplacesAndLeavesNoTemp) {
  const TempDir dir("magcald-unit");
  const fs::path file = dir.path() / "session.json";
  ASSERT_FALSE(storage::write_file_atomic(file, "one"));
  ASSERT_FALSE(storage::write_file_atomic(file, "two"));
  EXPECT_EQ(read_text(file), "two");
  EXPECT_FALSE(fs::exists(file.string() + ".tmp"));
  EXPECT_TRUE(storage::write_file_atomic(dir.path() / "no" / "such" / "dir", "x").has_value());
}

TEST(ConvertSamples, AFiniteSampleThatWouldBeInfiniteIsRefusedAndNothingChanges) {
  // 1e308 uT is finite; in mG (x10) it is beyond the largest double.
  const std::vector<Eigen::Vector3d> stored = {{1, 2, 3}, {0, 1e308, 0}, {4, 5, 6}};
  std::vector<Eigen::Vector3d> samples = stored;
  const auto refused = convert_samples(samples, Unit::microtesla, Unit::milligauss, "s-1");
  ASSERT_TRUE(refused.has_value());
  EXPECT_EQ(refused->status, 422);
  EXPECT_EQ(refused->body["error"]["code"], "SAMPLES_OUT_OF_RANGE");
  const std::string message = refused->body["error"]["message"];
  EXPECT_NE(message.find("sample 1 of session 's-1'"), std::string::npos) << message;
  EXPECT_EQ(samples, stored);  // a refusal leaves them as stored

  // The same values the other way fit in a double, and are converted.
  EXPECT_FALSE(convert_samples(samples, Unit::microtesla, Unit::gauss, "s-1").has_value());
  EXPECT_EQ(samples[1], Eigen::Vector3d(0, 1e306, 0));
  EXPECT_EQ(samples[0], Eigen::Vector3d(0.01, 0.02, 0.03));

  // No factor at all: counts.
  const auto mismatch = convert_samples(samples, Unit::counts, Unit::microtesla, "s-1");
  ASSERT_TRUE(mismatch.has_value());
  EXPECT_EQ(mismatch->body["error"]["code"], "UNITS_MISMATCH");
}

TEST(UtcTime, FormatsInUtcWhateverTheLocalZone) {
  // 1781253000 s after the epoch is 2026-06-12 08:30:00 UTC; TZ must not move it.
  const auto time = std::chrono::system_clock::from_time_t(1781253000);
  const std::string previous = getenv("TZ") ? getenv("TZ") : "";
  setenv("TZ", "XYZ-12:45", 1);  // POSIX form (no tzdata needed): local = UTC + 12:45
  tzset();
  EXPECT_EQ(utc_iso8601(time), "2026-06-12T08:30:00Z");
  EXPECT_EQ(utc_iso8601_ms(time + std::chrono::microseconds(125900)), "2026-06-12T08:30:00.125Z");
  EXPECT_EQ(format_utc(time, "%Y%m%d-%H%M%S"), "20260612-083000");
  previous.empty() ? unsetenv("TZ") : setenv("TZ", previous.c_str(), 1);
  tzset();
}

// Both forms read back: whole seconds (sessions' times, self-tests in files written before the
// milliseconds) and milliseconds; anything else is no time.
TEST(UtcTime, ReadsBackWholeSecondsAndMillisecondsAndNothingElse) {
  using std::chrono::milliseconds;
  const auto whole = std::chrono::system_clock::from_time_t(1781253000);
  EXPECT_EQ(parse_utc_iso8601("2026-06-12T08:30:00Z"), whole);
  EXPECT_EQ(parse_utc_iso8601("2026-06-12T08:30:00.000Z"), whole);
  EXPECT_EQ(parse_utc_iso8601("2026-06-12T08:30:00.999Z"), whole + milliseconds(999));
  const auto ms = whole + milliseconds(7);
  EXPECT_EQ(parse_utc_iso8601(utc_iso8601_ms(ms)), ms);
  for (const char* text : {"2026-06-12T08:30:00", "2026-06-12T08:30:00.12Z",
                           "2026-06-12T08:30:00.1234Z", "2026-06-12T08:30:00.12xZ",
                           "2026-06-12T08:30:00Z ", "2026-06-12T08:30:00+01:00", "yesterday"})
    EXPECT_FALSE(parse_utc_iso8601(text)) << text;
}

// A stop of magcald destroys the live fit while it waits for its next period: the wait must end
// at once, not run out. With a period of an hour, only a wake-up can end it within the bound.
TEST(LiveFit, DestroyedDuringAnHourLongWaitItEndsWithoutWaitingItOut) {
  struct Parts {
    TempDir dir{"magcald-unit"};
    boost::asio::io_context io;
    SessionStore store{dir.path()};
    DeviceReader device{io, DeviceConfig{}, store};
    std::optional<LiveFit> live_fit;
  };
  auto* parts = new Parts;  // not freed if the wait hangs: the hung thread still uses it
  parts->store.load();
  ASSERT_TRUE(parts->store.start({}));
  parts->store.add_samples(ring(200), magcal::Unit::microtesla, SessionStore::Clock::now());
  parts->live_fit.emplace(parts->store, parts->device, std::chrono::hours(1));
  std::atomic<bool> destroyed{false};
  std::thread stopper([&] {
    parts->live_fit.reset();
    destroyed = true;
  });
  // Generous: the stop takes milliseconds; a destructor that waits out the period takes an hour.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (!destroyed && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  if (!destroyed) {
    stopper.detach();
    FAIL() << "the live fit's destructor still waits after 60 s";
  }
  stopper.join();
  delete parts;
}

namespace {

// The command frames the reader wrote to `pty`'s slave so far, read until none waits.
bool ready_now(const std::future<CommandResult>& future) {
  return future.wait_for(std::chrono::seconds(0)) == std::future_status::ready;
}

}  // namespace

// The SIGTERM handler stops the reader on the I/O thread and then waits for the HTTP workers,
// so a command still posted to that thread is never run: the stop itself must end it. Here the
// test is the I/O thread, and the command is posted and not yet run when the stop comes.
TEST(DeviceReader, ACommandQueuedWhenTheReaderStopsEndsAtOnceAndNoneCanBeQueuedAfter) {
  const TempDir dir("magcald-unit");
  SessionStore store(dir.path());
  store.load();
  magcal::testing::PtyPair pty;
  DeviceConfig config;
  config.path = config.display_path = pty.slave_path();
  config.format = magcal::protocol::Format::binary;
  boost::asio::io_context io;
  DeviceReader device(io, config, store);
  ASSERT_EQ(device.start(), std::nullopt);
  ASSERT_TRUE(device.status().connected) << device.status().error.value_or("");
  magcal::testing::PtyCommands written(pty);
  ASSERT_EQ(written.new_frames().size(), 1u);  // the identify of the connect
  // An hour: only the stop can end it within the test.
  auto queued = device.send_command(magcal::protocol::Command::identify, {}, std::chrono::hours(1));
  device.stop();
  ASSERT_TRUE(ready_now(queued)) << "a command queued before the stop waits for its timeout";
  EXPECT_EQ(queued.get().outcome, CommandResult::Outcome::stopping);
  auto late = device.send_command(magcal::protocol::Command::identify, {}, std::chrono::hours(1));
  ASSERT_TRUE(ready_now(late)) << "a command asked after the stop waits for its timeout";
  EXPECT_EQ(late.get().outcome, CommandResult::Outcome::stopping);
  io.poll();  // the posted command runs now: it is ended already and is not sent
  EXPECT_TRUE(written.new_frames().empty());
}

namespace {

// One HMC5883L reading as a bridge frames it.
std::vector<std::uint8_t> hmc_frame(std::uint16_t sequence) {
  std::uint8_t registers[6];
  magcal_pack_registers(registers, MAGCAL_CHIP_HMC5883L, 100, 200, 300);
  std::vector<std::uint8_t> bytes(MAGCAL_FRAME_SIZE);
  magcal_frame_encode(bytes.data(), sequence, MAGCAL_CHIP_HMC5883L, 1, registers);
  return bytes;
}

}  // namespace

// A bridge that stays open and sends nothing for longer than kSilentAfter moves the unit epoch
// on: while the silence goes on, and once its end is seen, by one silence in all, so a test made
// before it is of another epoch whether it is judged during the silence or after.
TEST(DeviceReader, ASilenceOfTheBridgeIsOneMoreSilenceOfItsUnitEpochDuringItAndAfter) {
  const TempDir dir("magcald-unit");
  SessionStore store(dir.path());
  store.load();
  magcal::testing::PtyPair pty;
  DeviceConfig config;
  config.path = config.display_path = pty.slave_path();
  config.format = magcal::protocol::Format::binary;
  boost::asio::io_context io;
  DeviceReader device(io, config, store);
  ASSERT_EQ(device.start(), std::nullopt);
  ASSERT_TRUE(device.status().connected) << device.status().error.value_or("");
  const auto run_until = [&](auto condition) {
    return magcal::testing::wait_until(
        [&] {
          io.run_one_for(std::chrono::milliseconds(10));
          return condition();
        },
        std::chrono::seconds(20));
  };
  const auto frames = [&] { return device.status().counters.frames_ok; };
  const auto silences = [&] { return device.unit_epoch().value_or(UnitEpoch{}).silences; };
  pty.write(hmc_frame(0));
  ASSERT_TRUE(run_until([&] { return frames() == 1; }));
  const UnitEpoch heard = *device.unit_epoch();
  EXPECT_EQ(heard.silences, 0u);

  ASSERT_TRUE(run_until([&] { return silences() == 1; })) << "the silence going on never counted";
  pty.write(hmc_frame(1));
  ASSERT_TRUE(run_until([&] { return frames() == 2; }));
  const UnitEpoch after = *device.unit_epoch();
  EXPECT_EQ(after.silences, 1u) << "the frame that ends the silence counted it a second time";
  EXPECT_EQ(after.connection, heard.connection);
  EXPECT_EQ(after.sensor_losses, heard.sensor_losses);
  // A heartbeat is heard too: the next silence counts from it, so frames of any kind at a
  // bridge's pace never add one.
  std::vector<std::uint8_t> heartbeat(MAGCAL_FRAME_SIZE);
  magcal_heartbeat_encode(heartbeat.data(), 2);
  pty.write(heartbeat);
  ASSERT_TRUE(run_until([&] { return device.status().counters.heartbeats == 1; }));
  EXPECT_EQ(device.unit_epoch()->silences, 1u);
  device.stop();
}

// Unplugged and plugged in again at the same path: a command asked in between belongs to no
// connection, so it ends at once, and the device plugged in next gets only its own identify.
TEST(DeviceReader, ACommandAskedWhileUnpluggedEndsAtOnceAndIsNotWrittenToTheNextDevice) {
  const TempDir dir("magcald-unit");
  SessionStore store(dir.path());
  store.load();
  magcal::testing::LinkedTty tty("magcald-unit-link");  // the udev rule's link
  DeviceConfig config;
  config.path = config.display_path = tty.path().string();
  config.format = magcal::protocol::Format::binary;
  boost::asio::io_context io;
  DeviceReader device(io, config, store);
  ASSERT_EQ(device.start(), std::nullopt);
  ASSERT_TRUE(device.status().connected) << device.status().error.value_or("");
  const auto run_until = [&](auto condition) {
    return magcal::testing::wait_until(
        [&] {
          io.run_one_for(std::chrono::milliseconds(10));
          return condition();
        },
        std::chrono::seconds(20));
  };
  tty.unplug();
  ASSERT_TRUE(run_until([&] { return !device.status().connected; }));
  tty.plug();

  auto asked = device.send_command(magcal::protocol::Command::self_test, {}, std::chrono::hours(1));
  ASSERT_TRUE(ready_now(asked)) << "a command asked while unplugged waits for the I/O thread";
  EXPECT_EQ(asked.get().outcome, CommandResult::Outcome::disconnected);

  ASSERT_TRUE(run_until([&] { return device.status().connected; }));
  io.poll();
  const auto written = magcal::testing::PtyCommands(tty.pty()).new_frames();
  ASSERT_EQ(written.size(), 1u);
  EXPECT_EQ(written[0].command, MAGCAL_CMD_IDENTIFY);  // the connect's, not the self-test
  device.stop();
}

namespace {

// DeviceRoutes as magcald runs it: a DeviceReader on the built-in simulator's pty, on its own
// I/O thread, sessions started through DaemonService's POST /start. Only the wall clock is the
// test's, set by set_now(), so a self-test's age is judged without waiting for it.
class RoutesOnSim {
 public:
  explicit RoutesOnSim(std::chrono::system_clock::time_point now) : now_(now) {
    store_.load();
    DeviceConfig config;
    config.path = config.display_path = sim_.slave_path();
    config.format = magcal::protocol::Format::binary;
    device_.emplace(io_, config, store_);
    EXPECT_EQ(device_->start(), std::nullopt);
    sim_.start();
    io_thread_ = std::thread([this] { io_.run(); });
    routes_.emplace(*device_, store_, dir_.path(), [this] { return now_.load(); });
    service_.emplace(store_, *device_, /*auth_required=*/false);
    service_->set_device_routes(&*routes_);
  }
  ~RoutesOnSim() {
    service_.reset();
    routes_.reset();
    // The reader and the simulator are the I/O thread's to stop, as on SIGTERM.
    boost::asio::post(io_, [this] {
      device_->stop();
      sim_.stop();
      io_.stop();
    });
    io_thread_.join();
  }
  RoutesOnSim(const RoutesOnSim&) = delete;
  RoutesOnSim& operator=(const RoutesOnSim&) = delete;

  void set_now(std::chrono::system_clock::time_point now) { now_ = now; }
  bool identified() const { return device_->identity().has_value(); }
  DeviceRoutes& routes() { return *routes_; }
  DaemonService& service() { return *service_; }
  fs::path session_file(const std::string& id, const char* name) const {
    return dir_.path() / "sessions" / id / name;
  }

 private:
  static magcal::sim::SimOptions sim_options() {
    magcal::sim::SimOptions options;
    options.format = magcal::protocol::Format::binary;
    return options;
  }
  const TempDir dir_{"magcald-unit"};
  SessionStore store_{dir_.path()};
  boost::asio::io_context io_{1};
  SimBridge sim_{io_, sim_options()};
  std::optional<DeviceReader> device_;
  std::atomic<std::chrono::system_clock::time_point> now_;
  std::thread io_thread_;
  std::optional<DeviceRoutes> routes_;
  std::optional<DaemonService> service_;
};

}  // namespace

// A session takes a pending self-test run at most kPendingSelfTestMaxAge (10 min) before its
// start, and one whose time is more than a minute ahead of the clock (the clock set back) not
// at all: each row moves the wall clock between the self-test and POST /start. `at` holds the
// milliseconds and the age is judged in whole ones, so the bound holds to the millisecond: a
// run at 09:00:00.999 written as 09:00:00 would be judged 999 ms too old.
TEST(DeviceRoutes, APendingSelfTestIsTakenOnlyWithinTenMinutesOfItsRun) {
  using namespace std::chrono_literals;
  static constexpr const char* kTooOld =
      "run more than 10 minutes before: a session takes a self-test run at most 10 minutes "
      "before its start; run it again";
  struct Row {
    const char* what;
    std::chrono::microseconds moved;  // the clock at POST /start, from the self-test's run
    bool taken;
  } const rows[] = {
      {"started at once", 0s, true},
      {"ten minutes old", 10min, true},
      {"ten minutes old and less than the next millisecond", 10min + 599us, true},
      {"a millisecond older than ten minutes", 10min + 600us, false},
      {"a second older than ten minutes", 10min + 1s, false},
      {"an hour old", 1h, false},
      {"its time a minute ahead of the clock", -1min, true},
      {"its time a minute and a millisecond ahead of the clock", -1min - 1ms, false},
  };
  // 400 us into the millisecond 09:00:00.999: `at` keeps the millisecond, the row's clock at
  // POST /start is judged by its own, 10min + 600us is 09:10:01.000.
  const auto ran = *parse_utc_iso8601("2026-03-02T09:00:00.999Z") + 400us;
  // One daemon's parts per row; an ASSERT ends its row only.
  const auto judge = [&](const Row& row) {
    RoutesOnSim parts(ran);
    ASSERT_TRUE(
        magcal::testing::wait_until([&] { return parts.identified(); }, std::chrono::seconds(20)));
    const auto tested = parts.routes().self_test();
    ASSERT_EQ(tested.status, 200) << tested.body.dump();
    ASSERT_EQ(tested.body["at"], "2026-03-02T09:00:00.999Z");
    ASSERT_FALSE(tested.body.contains("not_taken")) << tested.body.dump();

    parts.set_now(ran + row.moved);
    const auto started = parts.service().start_session(nlohmann::json::object());
    ASSERT_EQ(started.status, 201) << started.body.dump();
    const std::string id = started.body["id"];
    const auto device = parts.routes().device();
    ASSERT_EQ(device.status, 200) << device.body.dump();
    if (row.taken) {
      nlohmann::json expected = tested.body;
      expected["session_id"] = id;
      EXPECT_EQ(device.body["self_tests"], nlohmann::json::array({expected}));
      EXPECT_EQ(device.body["pending_self_tests"], nlohmann::json::array());
      const auto stored = storage::read_small_file(parts.session_file(id, "selftest.json"));
      ASSERT_TRUE(stored);
      EXPECT_EQ(nlohmann::json::parse(*stored)["self_tests"], nlohmann::json::array({expected}));
    } else {
      nlohmann::json expected = tested.body;
      expected["not_taken"] = kTooOld;
      EXPECT_EQ(device.body["self_tests"], nlohmann::json::array());
      EXPECT_EQ(device.body["pending_self_tests"], nlohmann::json::array({expected}));
      EXPECT_FALSE(fs::exists(parts.session_file(id, "selftest.json")));
    }
  };
  for (const Row& row : rows) {
    SCOPED_TRACE(row.what);
    judge(row);
  }
}

TEST(SessionStore, LimitsStopWithTheirReason) {
  const TempDir dir("magcald-unit");
  SessionStore store(dir.path());
  store.load();
  StartRequest request;
  request.max_samples = 50;
  ASSERT_TRUE(store.start(request));
  EXPECT_FALSE(store.start({})) << "a second collecting session must be refused";
  store.add_samples(ring(80), magcal::Unit::microtesla, SessionStore::Clock::now());
  const auto session = store.current_session_json();
  EXPECT_EQ(session["state"], "stopped");
  EXPECT_EQ(session["stop_reason"], "max_samples");
  EXPECT_EQ(session["samples"], 50);
  EXPECT_EQ(storage::read_samples_csv(dir.path() / "sessions" / session["id"].get<std::string>() /
                                      "samples.csv")
                .samples.size(),
            50u);

  StartRequest coverage;
  coverage.auto_stop_coverage = 0.5;
  ASSERT_TRUE(store.start(coverage));
  store.add_samples(ring(2000), magcal::Unit::microtesla, SessionStore::Clock::now());
  store.tick(SessionStore::Clock::now());
  const auto covered = store.current_session_json();
  EXPECT_EQ(covered["stop_reason"], "coverage");
  EXPECT_GE(covered["coverage"]["fraction"].get<double>(), 0.5);
}

TEST(SessionStore, ReloadRecoversCollectingSessionAndSetsAsideDamage) {
  const TempDir dir("magcald-unit");
  std::string id;
  {
    SessionStore store(dir.path());
    store.load();
    id = (*store.start({}))["id"];
    store.add_samples(ring(300), magcal::Unit::microtesla, SessionStore::Clock::now());
    store.flush();  // as the 0.5 s tick would; then the process "dies" without stopping
    store.store_result(id, {{"quality", {{"verdict", "good"}}}, {"calibration", {}}}, "good");
  }
  const fs::path session_dir = dir.path() / "sessions" / id;
  // A torn last line, as kill -9 mid-write leaves it, and a damaged latest_result.json.
  std::ofstream(session_dir / "samples.csv", std::ios::app) << "12.5,-3";
  write_text(dir.path() / "latest_result.json", "{\"result\": [tru");

  SessionStore reloaded(dir.path());
  reloaded.load();
  const auto session = reloaded.current_session_json();
  EXPECT_EQ(session["id"], id);
  EXPECT_EQ(session["state"], "stopped");
  EXPECT_EQ(session["stop_reason"], "daemon_restart");
  EXPECT_EQ(session["samples"], 300);
  EXPECT_EQ(session["has_result"], true);
  const auto storage_status = reloaded.storage_json();
  EXPECT_EQ(storage_status["torn_lines_dropped"], 1);
  ASSERT_EQ(storage_status["set_aside"].size(), 1u);
  EXPECT_NE(storage_status["set_aside"][0].get<std::string>().find("latest_result.json.corrupt-"),
            std::string::npos);
  // The latest result falls back to the session's own result.json.
  ASSERT_TRUE(reloaded.latest_result());
  EXPECT_EQ(reloaded.latest_result_summary()["result_seq"], 1);

  // A garbage session.json does not block start-up: the session is rebuilt from its samples,
  // and how it stopped is not known, so not claimed.
  write_text(session_dir / "session.json", "\x01\x02 not json");
  SessionStore again(dir.path());
  again.load();
  EXPECT_EQ(again.current_session_json()["samples"], 300);
  EXPECT_TRUE(again.current_session_json()["stop_reason"].is_null());
  EXPECT_EQ(again.storage_json()["set_aside"].size(), 1u);
  // Next session numbers continue after the old ones.
  const auto next = again.start({});
  ASSERT_TRUE(next);
  EXPECT_EQ((*next)["id"].get<std::string>().substr((*next)["id"].get<std::string>().rfind('-')),
            "-2");
}

// A session the daemon died collecting is recovered with the rate its samples came at: from
// its first sample's time in session.json (to the millisecond) to its samples file's last
// write, not over whole seconds from its start.
TEST(SessionStore, ARecoveredSessionsRateIsFromItsFirstToItsLastSampleToTheMillisecond) {
  const TempDir dir("magcald-unit");
  std::string id;
  std::string first_text;
  {
    SessionStore store(dir.path());
    store.load();
    id = (*store.start({}))["id"];
    const auto t0 = SessionStore::Clock::now();
    store.add_samples(ring(1), magcal::Unit::microtesla, t0 + std::chrono::milliseconds(1234));
    store.add_samples(ring(240), magcal::Unit::microtesla, t0 + std::chrono::milliseconds(1500));
    store.flush();  // as the 0.5 s tick would; then the process "dies" without stopping
    first_text = store.current_session_json()["first_sample_at"];
  }
  const auto first = parse_utc_iso8601(first_text);
  ASSERT_TRUE(first) << first_text;
  EXPECT_EQ(first_text.size(), 24u) << "to the millisecond: " << first_text;
  // The samples file last written 1.6 s after the first sample: 240 intervals in 1.6 s.
  const fs::path samples = dir.path() / "sessions" / id / "samples.csv";
  const auto written = *first + std::chrono::milliseconds(1600);
  const auto since_epoch = written.time_since_epoch();
  const auto whole = std::chrono::duration_cast<std::chrono::seconds>(since_epoch);
  const struct timespec times[2] = {
      {0, UTIME_OMIT},
      {static_cast<time_t>(whole.count()),
       static_cast<long>(
           std::chrono::duration_cast<std::chrono::nanoseconds>(since_epoch - whole).count())}};
  ASSERT_EQ(::utimensat(AT_FDCWD, samples.c_str(), times, 0), 0) << std::strerror(errno);

  SessionStore reloaded(dir.path());
  reloaded.load();
  const auto session = reloaded.current_session_json();
  EXPECT_EQ(session["stop_reason"], "daemon_restart");
  EXPECT_EQ(session["samples"], 241);
  EXPECT_EQ(session["first_sample_at"], first_text);
  EXPECT_EQ(session["rate_hz"], 150.0) << "240 intervals in 1.6 s";
  // Read back again, a recovered session says the same.
  reloaded.flush();
  SessionStore again(dir.path());
  again.load();
  EXPECT_EQ(again.current_session_json()["rate_hz"], 150.0);
}

TEST(StateDir, LoadRecoversTheNewestCollectingSessionAndKeepsOnlyItsSamples) {
  // Files written by hand, as a crash leaves them, read by StateDir alone (no store, no lock).
  const TempDir dir("magcald-unit");
  const fs::path older = dir.path() / "sessions" / "20260101-100000-3";
  const fs::path newest = dir.path() / "sessions" / "20260101-110000-7";
  fs::create_directories(older);
  fs::create_directories(newest);
  fs::create_directories(dir.path() / "sessions" / "not-a-session");
  write_text(older / "session.json",
             R"({"id": "20260101-100000-3", "state": "stopped", "samples": 2,
                 "started_at": "2026-01-01T10:00:00Z", "stop_reason": "requested"})");
  write_text(older / "samples.csv", "x,y,z\n1,2,3\n4,5,6\n");
  write_text(newest / "session.json",
             R"({"id": "20260101-110000-7", "state": "collecting", "label": "rig 3"})");
  // Two good lines, a malformed one and a torn last line.
  write_text(newest / "samples.csv", "x,y,z\n1,2,3\nnot,a,line\n4,5,6\n7,8");

  const StateDir state_dir(dir.path());
  const StateDir::Loaded loaded = state_dir.load();
  EXPECT_TRUE(loaded.errors.empty());
  ASSERT_EQ(loaded.sessions.size(), 2u);  // the odd directory is ignored
  const auto& first = loaded.sessions[0];
  EXPECT_EQ(first.session.id, "20260101-100000-3");
  EXPECT_FALSE(first.recovered);
  EXPECT_EQ(first.session.sample_count, 2u);
  EXPECT_EQ(first.session.samples.size(), 0u);  // an older stopped session stays on disk
  const auto& last = loaded.sessions[1];
  EXPECT_EQ(last.session.id, "20260101-110000-7");
  EXPECT_TRUE(last.recovered);
  EXPECT_FALSE(last.session.collecting);
  EXPECT_EQ(last.session.stop_reason, StopReason::daemon_restart);
  EXPECT_EQ(last.session.label, "rig 3");
  EXPECT_EQ(last.session.sample_count, 2u);
  ASSERT_EQ(last.session.samples.size(), 2u);
  EXPECT_EQ(last.session.samples[1], Eigen::Vector3d(4, 5, 6));
  // The counter continues above the highest id seen, whatever the start order.
  EXPECT_EQ(loaded.next_session_number, 8u);
  EXPECT_EQ(loaded.torn_lines_dropped, 1u);
  // The malformed original is set aside and the file rewritten with what parses.
  ASSERT_EQ(loaded.set_aside.size(), 1u);
  EXPECT_NE(loaded.set_aside[0].find("samples.csv.corrupt-"), std::string::npos);
  EXPECT_EQ(read_text(newest / "samples.csv"), "x,y,z\n1,2,3\n4,5,6\n");
  EXPECT_EQ(state_dir.session_file("20260101-110000-7", StateDir::kSamplesFile).full(),
            newest / "samples.csv");
  // A second load finds nothing more to drop or set aside.
  const StateDir::Loaded again = state_dir.load();
  EXPECT_EQ(again.torn_lines_dropped, 0u);
  EXPECT_TRUE(again.set_aside.empty());
}

// The spellings of no row are not served: a session.json's stop_reason that is none of the
// table's (a hand edit, a newer magcald) loads as null, the rest of the session as written.
TEST(StateDir, AStopReasonOfNoRowIsLoadedAsNullNotServedVerbatim) {
  const TempDir dir("magcald-unit");
  const fs::path session = dir.path() / "sessions" / "20260101-100000-1";
  fs::create_directories(session);
  write_text(session / "session.json",
             R"({"id": "20260101-100000-1", "state": "stopped", "samples": 2, "label": "rig 3",
                 "started_at": "2026-01-01T10:00:00Z", "stop_reason": "banana"})");
  write_text(session / "samples.csv", "x,y,z\n1,2,3\n4,5,6\n");
  SessionStore store(dir.path());
  store.load();
  const auto served = store.session_json("20260101-100000-1");
  ASSERT_TRUE(served);
  EXPECT_TRUE((*served)["stop_reason"].is_null()) << (*served)["stop_reason"];
  EXPECT_EQ((*served)["state"], "stopped");
  EXPECT_EQ((*served)["label"], "rig 3");
  EXPECT_EQ((*served)["samples"], 2);
  // A known one loads as itself.
  write_text(session / "session.json",
             R"({"id": "20260101-100000-1", "state": "stopped", "stop_reason": "units_changed"})");
  const StateDir::Loaded loaded = StateDir(dir.path()).load();
  ASSERT_EQ(loaded.sessions.size(), 1u);
  EXPECT_EQ(loaded.sessions[0].session.stop_reason, StopReason::units_changed);
}

// web/API.md's session object and /status list exactly the spellings of the tables.
TEST(SessionNames, ApiMdListsEveryStopReasonAndStateOfTheTables) {
  const std::string api = read_text(MAGCAL_API_MD);
  const std::string session =
      magcal::testing::json_sketch(magcal::testing::section(api, "## Session object"));
  const std::string status =
      magcal::testing::json_sketch(magcal::testing::section(api, "## /status"));
  std::set<std::string> reasons, states;
  for (const auto& row : kStopReasonNames) reasons.insert(row.name);
  for (const auto& row : kSessionStateNames) states.insert(row.name);
  EXPECT_EQ(reasons.size(), std::size(kStopReasonNames));  // no name twice
  EXPECT_EQ(magcal::testing::sketch_alternatives(session, "stop_reason"), reasons);
  EXPECT_EQ(magcal::testing::sketch_alternatives(status, "state"), states);
  states.erase(to_string(SessionState::idle));  // a session is never idle, only the store
  EXPECT_EQ(magcal::testing::sketch_alternatives(session, "state"), states);
  for (const auto& row : kStopReasonNames)
    EXPECT_EQ(parse_stop_reason(to_string(row.value)), row.value) << row.name;
}

// The page says every stop reason the daemon can send in words (web/static/stop_reasons.js):
// its table has a key for each name of kStopReasonNames and none other, with words that are
// not the code again.
TEST(SessionNames, ThePageHasWordsForEveryStopReasonOfTheTable) {
  const std::string page = read_text(MAGCAL_PAGE_STOP_REASONS);
  const std::string open = "export const STOP_REASONS = {\n";
  const auto begin = page.find(open);
  ASSERT_NE(begin, std::string::npos) << "no STOP_REASONS table in " << MAGCAL_PAGE_STOP_REASONS;
  const auto end = page.find("\n};", begin);
  ASSERT_NE(end, std::string::npos);
  std::istringstream table(page.substr(begin + open.size(), end - begin - open.size()));
  // One entry a line: `  code: 'words',`.
  const std::regex entry(R"(^  ([a-z_]+): '([^']+)',$)");
  std::set<std::string> page_codes;
  for (std::string line; std::getline(table, line);) {
    std::smatch match;
    ASSERT_TRUE(std::regex_match(line, match, entry)) << "not one entry a line: " << line;
    EXPECT_NE(match[2].str(), match[1].str()) << "words, not the code";
    EXPECT_TRUE(page_codes.insert(match[1].str()).second) << match[1] << " twice";
  }
  std::set<std::string> daemon_codes;
  for (const auto& row : kStopReasonNames) daemon_codes.insert(row.name);
  EXPECT_EQ(page_codes, daemon_codes);
}

// The keys of one of issue_advice.js's tables, `export const NAME = {`, one entry a line:
// `  key: 'words',` (quotes escaped inside) or `  key: null,`, keys matching `key`.
std::set<std::string> page_advice_keys(const std::string& name, const std::string& key) {
  const std::string page = read_text(MAGCAL_PAGE_ISSUE_ADVICE);
  const std::string open = "export const " + name + " = {\n";
  const auto begin = page.find(open);
  EXPECT_NE(begin, std::string::npos) << "no " << name << " table in " << MAGCAL_PAGE_ISSUE_ADVICE;
  if (begin == std::string::npos) return {};
  const auto end = page.find("\n};", begin);
  EXPECT_NE(end, std::string::npos);
  if (end == std::string::npos) return {};
  std::istringstream table(page.substr(begin + open.size(), end - begin - open.size()));
  const std::regex entry("^  (" + key + R"(): ('([^'\\]|\\.)+'|null),$)");
  std::set<std::string> keys;
  for (std::string line; std::getline(table, line);) {
    std::smatch match;
    EXPECT_TRUE(std::regex_match(line, match, entry)) << "not one entry a line: " << line;
    EXPECT_TRUE(keys.insert(match[1].str()).second) << match[1] << " twice";
  }
  return keys;
}

// The page has advice for every issue code a fit can give (web/static/issue_advice.js): its
// table has a key for each to_string(IssueCode) and none other, with words or null.
TEST(FitNames, ThePageHasAdviceForEveryIssueCode) {
  const std::set<std::string> page_codes = page_advice_keys("ISSUE_ADVICE", "[A-Z_]+");
  std::set<std::string> fit_codes;
  // prior_mismatch is the enum's last (fit.hpp).
  for (int code = 0; code <= static_cast<int>(magcal::fit::IssueCode::prior_mismatch); ++code)
    fit_codes.insert(magcal::fit::to_string(static_cast<magcal::fit::IssueCode>(code)));
  EXPECT_EQ(fit_codes.size(), 9u);
  EXPECT_EQ(page_codes, fit_codes);
}

// The page has words for every remedy a prior that no longer fits can ask for (issue_advice.js
// PRIOR_REMEDY_ADVICE): a key for each to_string(PriorRemedy) and none other.
TEST(FitNames, ThePageHasAdviceForEveryPriorRemedy) {
  const std::set<std::string> page_remedies = page_advice_keys("PRIOR_REMEDY_ADVICE", "[a-z_]+");
  std::set<std::string> fit_remedies;
  // give_units is the enum's last (fit.hpp).
  for (int remedy = 0; remedy <= static_cast<int>(magcal::fit::PriorRemedy::give_units); ++remedy)
    fit_remedies.insert(magcal::fit::to_string(static_cast<magcal::fit::PriorRemedy>(remedy)));
  EXPECT_EQ(fit_remedies.size(), 3u);
  EXPECT_EQ(page_remedies, fit_remedies);
}

// The page has advice for every acceptance check a result can fail (issue_advice.js
// ACCEPTANCE_ADVICE): a key for each of report's checks and field_mismatch, and none other.
TEST(FitNames, ThePageHasAdviceForEveryAcceptanceCheck) {
  const std::set<std::string> page_names = page_advice_keys("ACCEPTANCE_ADVICE", "[a-z_]+");
  std::set<std::string> checks;
  for (const std::string& name : magcal::report::acceptance_check_names()) checks.insert(name);
  checks.insert("field_mismatch");  // fails a verification whatever the limits
  EXPECT_GT(checks.size(), 10u);
  EXPECT_EQ(page_names, checks);
}

// A fit refused for its prior (report's InputRefusal codes naming a prior) asks nothing of the
// samples, so the page must not give the default advice, a new session through the whole
// sphere: issue_advice.js REFUSAL_ADVICE has words for each of them.
TEST(FitNames, ThePageAdvisesEveryRefusalOfAPriorAsOneThatKeepsTheSamples) {
  const std::set<std::string> page_codes = page_advice_keys("REFUSAL_ADVICE", "[A-Z_]+");
  int priors = 0;
  // bad_calibration is the enum's last (report.hpp).
  for (int r = 0; r <= static_cast<int>(magcal::report::InputRefusal::bad_calibration); ++r) {
    const std::string code =
        magcal::report::to_string(static_cast<magcal::report::InputRefusal>(r));
    if (code.find("PRIOR") == std::string::npos) continue;
    ++priors;
    EXPECT_FALSE(magcal::report::refusal_depends_on_samples(code)) << code;
    EXPECT_EQ(page_codes.count(code), 1u) << code << " has no words in REFUSAL_ADVICE";
  }
  EXPECT_EQ(priors, 3);
}

TEST(StateDir, ASessionDirWithNeitherSessionJsonNorSamplesIsSkippedSayingSo) {
  // What a crash leaves of a session whose session.json never reached the disk: its directory,
  // perhaps a verification. The others load; the counter stays above its id.
  const TempDir dir("magcald-unit");
  const fs::path good = dir.path() / "sessions" / "20260101-100000-1";
  const fs::path bare = dir.path() / "sessions" / "20260101-110000-2";
  const fs::path empty = dir.path() / "sessions" / "20260101-120000-3";
  fs::create_directories(good);
  fs::create_directories(bare);
  fs::create_directories(empty);
  write_text(good / "session.json",
             R"({"id": "20260101-100000-1", "state": "stopped", "samples": 1})");
  write_text(good / "samples.csv", "x,y,z\n1,2,3\n");
  write_text(bare / "verification.json",
             R"({"result_seq": 4, "verified_at": "2026-01-01T11:00:05Z", "verification": {}})");

  ::testing::internal::CaptureStderr();
  const StateDir::Loaded loaded = StateDir(dir.path()).load();
  const std::string log = ::testing::internal::GetCapturedStderr();
  ASSERT_EQ(loaded.sessions.size(), 1u) << log;
  EXPECT_EQ(loaded.sessions[0].session.id, "20260101-100000-1");
  EXPECT_EQ(loaded.sessions[0].session.sample_count, 1u);
  EXPECT_EQ(loaded.next_session_number, 4u);
  EXPECT_EQ(loaded.result_seq, 4u);  // the skipped verification's seq is not given out again
  EXPECT_NE(log.find("skipping " + bare.string() +
                     " (no session.json and no samples.csv: the session never reached the disk, "
                     "it holds verification.json); left in place"),
            std::string::npos)
      << log;
  EXPECT_NE(log.find("skipping " + empty.string()), std::string::npos) << log;
  EXPECT_TRUE(fs::exists(bare / "verification.json"));
  EXPECT_TRUE(loaded.set_aside.empty());
}

TEST(SessionStore, AVerificationWaitsForItsSessionJsonToBeOnDisk) {
  const TempDir dir("magcald-unit");
  SessionStore store(dir.path());
  store.load();
  // Session ids are the UTC start second and a counter from 1: every id the start may take has
  // a directory where session.json.tmp cannot be made, so session.json never reaches the disk.
  const auto now = std::chrono::system_clock::now();
  for (int second = -1; second <= 30; ++second) {
    const std::time_t t = std::chrono::system_clock::to_time_t(now + std::chrono::seconds(second));
    char planted[32];
    std::strftime(planted, sizeof planted, "%Y%m%d-%H%M%S-1", std::gmtime(&t));
    fs::create_directories(dir.path() / "sessions" / planted / "session.json.tmp");
  }
  const std::string id = (*store.start({}))["id"];
  const fs::path session_dir = dir.path() / "sessions" / id;
  ASSERT_TRUE(fs::is_directory(session_dir / "session.json.tmp")) << id << " was not planted";
  ASSERT_FALSE(fs::exists(session_dir / "session.json"));
  EXPECT_EQ(store.storage_json()["ok"], false);

  const std::uint64_t seq = store.store_verification(id, {{"verdict", "good"}});
  ASSERT_NE(seq, 0u);
  // Not written into a directory whose session.json a crash now would leave missing.
  EXPECT_FALSE(fs::exists(session_dir / "verification.json"));
  store.flush();
  EXPECT_FALSE(fs::exists(session_dir / "verification.json"));

  fs::remove(session_dir / "session.json.tmp");
  store.flush();  // session.json first, then the verification in the same pass
  EXPECT_TRUE(fs::exists(session_dir / "session.json"));
  const auto saved = nlohmann::json::parse(read_text(session_dir / "verification.json"));
  EXPECT_EQ(saved["result_seq"], seq);
  EXPECT_EQ(saved["verification"]["verdict"], "good");
  EXPECT_EQ(store.storage_json()["ok"], true);
}

TEST(SessionStore, ConcurrentStartStopLeavesAtMostOneCollectingAndLosesNoSample) {
  const TempDir dir("magcald-unit");
  SessionStore store(dir.path());
  store.load();
  std::atomic<bool> done{false};
  std::atomic<std::uint64_t> fed{0};
  std::thread feeder([&] {
    const auto batch = ring(10);
    while (!done) {
      store.add_samples(batch, magcal::Unit::microtesla, SessionStore::Clock::now());
      fed += batch.size();
    }
  });
  std::vector<std::thread> clients;
  for (int i = 0; i < 100; ++i) {
    clients.emplace_back([&, i] {
      if (i % 3 == 0)
        store.start({});
      else if (i % 3 == 1)
        store.stop();
      else
        store.snapshot();
    });
  }
  for (auto& client : clients) client.join();
  done = true;
  feeder.join();
  store.stop();
  const auto sessions = store.sessions_json()["sessions"];
  int collecting = 0;
  std::uint64_t stored = 0;
  for (const auto& s : sessions) {
    collecting += s["state"] == "collecting" ? 1 : 0;
    stored += s["samples"].get<std::uint64_t>();
    // Every sample counted in memory reached the session's file.
    EXPECT_EQ(storage::read_samples_csv(dir.path() / "sessions" / s["id"].get<std::string>() /
                                        "samples.csv")
                  .samples.size(),
              s["samples"].get<std::uint64_t>());
  }
  EXPECT_EQ(collecting, 0);
  EXPECT_EQ(store.figures().samples_total, stored);
  EXPECT_LE(stored, fed.load());
}

TEST(Storage, TornLastLineIsCutFromTheFileSoARestartDoesNotCountItAgain) {
  const TempDir dir("magcald-unit");
  std::string id;
  {
    SessionStore store(dir.path());
    store.load();
    id = (*store.start({}))["id"];
    store.add_samples(ring(40), magcal::Unit::microtesla, SessionStore::Clock::now());
    store.flush();
  }
  const fs::path samples = dir.path() / "sessions" / id / "samples.csv";
  const std::string complete = read_text(samples);
  std::ofstream(samples, std::ios::app) << "12.5,-3";
  {
    SessionStore reloaded(dir.path());
    reloaded.load();
    EXPECT_EQ(reloaded.storage_json()["torn_lines_dropped"], 1);
    EXPECT_EQ(reloaded.current_session_json()["samples"], 40);
  }
  EXPECT_EQ(read_text(samples), complete);
  SessionStore again(dir.path());
  again.load();
  EXPECT_EQ(again.storage_json()["torn_lines_dropped"], 0);
  EXPECT_EQ(again.current_session_json()["samples"], 40);
}

TEST(SessionStore, StatusStateAndSessionStateAlwaysAgree) {
  const TempDir dir("magcald-unit");
  SessionStore store(dir.path());
  store.load();
  std::atomic<bool> done{false};
  std::thread toggler([&] {
    while (!done) {
      store.start({});
      store.stop();
    }
  });
  int disagreements = 0;
  for (int i = 0; i < 2000; ++i) {
    const auto status = store.status_json();
    if (status["session"].is_object() && status["session"]["state"] != status["state"])
      ++disagreements;
  }
  done = true;
  toggler.join();
  EXPECT_EQ(disagreements, 0);
}

// A session dir whose counter is near 2^64 (made by hand, or planted) must neither wrap the
// counter nor make an older session count as the newest after a restart.
TEST(SessionStore, SessionsAreOrderedByTheirCounterAPlantedHugeOneOldest) {
  const TempDir dir("magcald-unit");
  const std::string planted = "20200101-000000-18446744073709551614";
  fs::create_directories(dir.path() / "sessions" / planted);
  write_text(dir.path() / "sessions" / planted / "session.json",
             nlohmann::json{{"id", planted},
                            {"state", "stopped"},
                            {"started_at", "2020-01-01T00:00:00Z"},
                            {"stop_reason", "requested"},
                            {"samples", 0}}
                 .dump());
  std::vector<std::string> ids;
  {
    SessionStore store(dir.path());
    store.load();
    for (int i = 0; i < 3; ++i) {
      ids.push_back((*store.start({}))["id"]);
      store.stop();
    }
  }
  for (const auto& id : ids) {
    const auto number = std::stoull(id.substr(id.rfind('-') + 1));
    EXPECT_GE(number, 1u) << id;
    EXPECT_LT(number, 100u) << id << ": the counter followed the planted number";
  }
  SessionStore reloaded(dir.path());
  reloaded.load();
  EXPECT_EQ(reloaded.current_session_json()["id"], ids.back());
  const auto sessions = reloaded.sessions_json()["sessions"];
  ASSERT_EQ(sessions.size(), 4u);
  EXPECT_EQ(sessions[0]["id"], ids[2]);
  EXPECT_EQ(sessions[1]["id"], ids[1]);
  EXPECT_EQ(sessions[2]["id"], ids[0]);
  EXPECT_EQ(sessions[3]["id"], planted);
  const auto next = reloaded.start({});
  ASSERT_TRUE(next);
  EXPECT_EQ((*next)["id"].get<std::string>().substr((*next)["id"].get<std::string>().rfind('-')),
            "-4");
}

TEST(Log, EscapeMakesOneSafeLineAndKeepsUtf8Text) {
  EXPECT_EQ(log::escape("plain text 1.5 uT"), "plain text 1.5 uT");
  EXPECT_EQ(log::escape("a\nb\r\tc"), "a\\nb\\r\\tc");
  EXPECT_EQ(log::escape(std::string("nul\0esc\x1b[0m", 11)), "nul\\x00esc\\x1b[0m");
  EXPECT_EQ(log::escape("back\\slash"), "back\\\\slash");
  EXPECT_EQ(log::escape("caf\xc3\xa9 \xe2\x9c\x93"), "caf\xc3\xa9 \xe2\x9c\x93");  // é ✓ kept
  EXPECT_EQ(log::escape("csi\xc2\x9b"), "csi\\xc2\\x9b");                          // U+009B
  EXPECT_EQ(log::escape("bad\xff\xc3"), "bad\\xff\\xc3");  // not UTF-8, truncated sequence
  EXPECT_EQ(log::escape("\x7f"), "\\x7f");
}

TEST(SampleChunks, ViewsCopyAcrossChunkBoundsAndOutliveGrowthAndClear) {
  constexpr std::size_t kChunk = SampleChunks::kChunkSamples;
  SampleChunks chunks;
  const auto value = [](std::size_t i) {
    return Eigen::Vector3d(static_cast<double>(i), -static_cast<double>(i), 0.5);
  };
  for (std::size_t i = 0; i < 2 * kChunk + 5; ++i) chunks.push_back(value(i));
  ASSERT_EQ(chunks.size(), 2 * kChunk + 5);
  EXPECT_EQ(chunks[kChunk + 1], value(kChunk + 1));
  const auto view = chunks.view(kChunk - 2, 2 * kChunk + 3);
  for (std::size_t i = 2 * kChunk + 5; i < 3 * kChunk + 1; ++i) chunks.push_back(value(i));
  chunks.clear();  // the view keeps its chunks
  const auto copy = view.copy();
  ASSERT_EQ(copy.size(), kChunk + 5);
  for (std::size_t k = 0; k < copy.size(); ++k) ASSERT_EQ(copy[k], value(kChunk - 2 + k)) << k;
  EXPECT_EQ(chunks.view(0, 10).size(), 0u);
  chunks.push_back(value(7));
  EXPECT_EQ(chunks.view(0, SIZE_MAX).copy(), std::vector<Eigen::Vector3d>{value(7)});
  EXPECT_EQ(chunks.view(5, 3).size(), 0u);
}

TEST(SessionStore, ASessionWithoutMaxSamplesStopsAtTheDefaultLimit) {
  const TempDir dir("magcald-unit");
  {
    SessionStore store(dir.path());
    store.load();
    const auto session = store.start({});
    ASSERT_TRUE(session);
    EXPECT_EQ((*session)["max_samples"], 5'000'000) << "the documented default";
    EXPECT_EQ(SessionStore::kDefaultMaxSamples, 5'000'000u);
    store.stop();
  }
  SessionStore store(dir.path(), /*default_max_samples=*/300);
  store.load();
  ASSERT_TRUE(store.start({}));
  store.add_samples(ring(200), magcal::Unit::microtesla, SessionStore::Clock::now());
  store.add_samples(ring(200), magcal::Unit::microtesla, SessionStore::Clock::now());
  const auto session = store.current_session_json();
  EXPECT_EQ(session["state"], "stopped");
  EXPECT_EQ(session["stop_reason"], "max_samples");
  EXPECT_EQ(session["samples"], 300);
  EXPECT_EQ(session["max_samples"], 300);
  const auto range = store.copy_samples(100, 150);
  ASSERT_TRUE(range);
  ASSERT_EQ(range->samples.size(), 50u);
  const auto all = store.snapshot();
  EXPECT_EQ(range->samples[0], all->samples[100]);
  // An explicit max_samples above the default is honoured.
  StartRequest larger;
  larger.max_samples = 500;
  ASSERT_TRUE(store.start(larger));
  store.add_samples(ring(400), magcal::Unit::microtesla, SessionStore::Clock::now());
  EXPECT_EQ(store.current_session_json()["state"], "collecting");
}

// A session takes the unit of its first samples; samples of another unit later (a device swapped
// at the same path) stop it with the reason, so no fit ever mixes the two.
TEST(SessionStore, SamplesOfAnotherUnitStopTheSessionUnmixed) {
  const TempDir dir("magcald-unit");
  SessionStore store(dir.path());
  store.load();
  StartRequest request;
  request.units = "uT";  // what --units said before the format was known
  ASSERT_TRUE(store.start(request));
  store.add_samples(ring(100), magcal::Unit::counts, SessionStore::Clock::now());
  EXPECT_EQ(store.current_session_json()["units"], "counts");
  store.add_samples(ring(100), magcal::Unit::counts, SessionStore::Clock::now());
  store.add_samples(ring(50), magcal::Unit::microtesla, SessionStore::Clock::now());
  const auto session = store.current_session_json();
  EXPECT_EQ(session["state"], "stopped");
  EXPECT_EQ(session["stop_reason"], "units_changed");
  EXPECT_EQ(session["samples"], 200);
  EXPECT_EQ(session["units"], "counts");
  const std::string file =
      read_text(dir.path() / "sessions" / session["id"].get<std::string>() / "samples.csv");
  EXPECT_EQ(file.rfind("x_counts,y_counts,z_counts\n", 0), 0u) << file.substr(0, 40);
  EXPECT_EQ(storage::read_samples_csv(dir.path() / "sessions" / session["id"].get<std::string>() /
                                      "samples.csv")
                .samples.size(),
            200u);
}

namespace {

// `count` samples as binary frames of `chip` give them (text lines name no chip).
std::vector<magcal::protocol::Sample> of_chip(std::optional<magcal::protocol::Chip> chip,
                                              int count) {
  auto samples = ring(count);
  for (auto& sample : samples) sample.chip = chip;
  return samples;
}

std::size_t csv_rows(const fs::path& state_dir, const nlohmann::json& session) {
  return storage::read_samples_csv(state_dir / "sessions" / session["id"].get<std::string>() /
                                   "samples.csv")
      .samples.size();
}

}  // namespace

// A session holds one chip's samples: a frame of another chip (a bridge swapped at the same path,
// or re-identified mid-read) stops it, with what came before that frame kept and nothing after.
TEST(SessionStore, SamplesOfAnotherChipStopTheSessionUnmixed) {
  using magcal::protocol::Chip;
  const TempDir dir("magcald-chip");
  SessionStore store(dir.path());
  store.load();
  StartRequest request;
  request.units = "uT";
  request.chip = "hmc5883l";
  request.chip_source = magcal::ChipSource::device;  // identify's answer
  ASSERT_TRUE(store.start(request));
  store.add_samples(of_chip(Chip::hmc5883l, 100), magcal::Unit::microtesla,
                    SessionStore::Clock::now());
  auto batch = of_chip(Chip::hmc5883l, 30);
  const auto qmc = of_chip(Chip::qmc5883l, 20);
  batch.insert(batch.end(), qmc.begin(), qmc.end());
  store.add_samples(batch, magcal::Unit::microtesla, SessionStore::Clock::now());
  const auto session = store.current_session_json();
  EXPECT_EQ(session["state"], "stopped");
  EXPECT_EQ(session["stop_reason"], "chip_changed");
  EXPECT_EQ(session["samples"], 130);
  EXPECT_EQ(session["chip"], "hmc5883l");
  EXPECT_EQ(session["chip_source"], "device");
  EXPECT_EQ(csv_rows(dir.path(), session), 130u);
}

// The first samples fix the chip, whoever named it at the start (nothing is of the start's chip
// yet); later samples must be of it. A text line names no chip: it does not fit a session whose
// frames named theirs, and a session of text lines takes no frame, even of its configured chip.
TEST(SessionStore, TheFirstSamplesFixTheChipAndLaterOnesMustBeOfIt) {
  using magcal::protocol::Chip;
  const TempDir dir("magcald-chip-first");
  SessionStore store(dir.path());
  store.load();
  const auto now = SessionStore::Clock::now;
  StartRequest identified;  // identify said HMC5883L, then a QMC5883L's frames came first
  identified.units = "uT";
  identified.chip = "hmc5883l";
  identified.chip_source = magcal::ChipSource::device;
  ASSERT_TRUE(store.start(identified));
  store.add_samples(of_chip(Chip::qmc5883l, 50), magcal::Unit::microtesla, now());
  auto session = store.current_session_json();
  EXPECT_EQ(session["state"], "collecting");
  EXPECT_EQ(session["chip"], "qmc5883l");
  EXPECT_EQ(session["chip_source"], "device");
  store.add_samples(of_chip(std::nullopt, 10), magcal::Unit::microtesla, now());
  session = store.current_session_json();
  EXPECT_EQ(session["stop_reason"], "chip_changed") << "a text line of an unknown chip";
  EXPECT_EQ(session["samples"], 50);

  StartRequest configured;  // --chip hmc5883l over a text device
  configured.units = "uT";
  configured.chip = "hmc5883l";
  configured.chip_source = magcal::ChipSource::configured;
  ASSERT_TRUE(store.start(configured));
  store.add_samples(of_chip(std::nullopt, 40), magcal::Unit::microtesla, now());
  store.add_samples(of_chip(std::nullopt, 40), magcal::Unit::microtesla, now());
  auto batch = of_chip(std::nullopt, 10);  // a bridge of its chip plugged in mid-read
  const auto frames = of_chip(Chip::hmc5883l, 40);
  batch.insert(batch.end(), frames.begin(), frames.end());
  store.add_samples(batch, magcal::Unit::microtesla, now());
  session = store.current_session_json();
  EXPECT_EQ(session["stop_reason"], "chip_changed") << "its lines never said the frames' chip";
  EXPECT_EQ(session["samples"], 90);
  EXPECT_EQ(session["chip"], "hmc5883l");
  EXPECT_EQ(session["chip_source"], "configured") << "its text lines named nothing";
  EXPECT_EQ(csv_rows(dir.path(), session), 90u);
}

// A count is a field only at its gain: a session in counts holds one gain code's frames, the
// first frame's; a frame at another stops it with what came before kept. In uT every frame is
// converted by its own gain, so a change is no stop there.
TEST(SessionStore, InCountsFramesAtAnotherGainStopTheSessionUnmixed) {
  using magcal::protocol::Chip;
  const TempDir dir("magcald-gain");
  SessionStore store(dir.path());
  store.load();
  const auto now = SessionStore::Clock::now;
  const auto at_gain = [](std::uint8_t gain_code, int count) {
    auto samples = of_chip(Chip::hmc5883l, count);
    for (auto& sample : samples) sample.gain_code = gain_code;
    return samples;
  };
  StartRequest counts;
  counts.units = "counts";
  counts.chip = "hmc5883l";
  counts.chip_source = magcal::ChipSource::device;
  ASSERT_TRUE(store.start(counts));
  store.add_samples(at_gain(5, 60), magcal::Unit::counts, now());
  auto batch = at_gain(5, 15);
  const auto reset = at_gain(1, 30);
  batch.insert(batch.end(), reset.begin(), reset.end());
  store.add_samples(batch, magcal::Unit::counts, now());
  auto session = store.current_session_json();
  EXPECT_EQ(session["state"], "stopped");
  EXPECT_EQ(session["stop_reason"], "gain_changed");
  EXPECT_EQ(session["samples"], 75);
  EXPECT_EQ(session["gain_code"], 5) << "the gain of every sample it holds";
  EXPECT_EQ(csv_rows(dir.path(), session), 75u);

  StartRequest microtesla = counts;
  microtesla.units = "uT";
  ASSERT_TRUE(store.start(microtesla));
  store.add_samples(at_gain(5, 60), magcal::Unit::microtesla, now());
  EXPECT_EQ(store.current_session_json()["gain_code"], 5);
  store.add_samples(at_gain(1, 60), magcal::Unit::microtesla, now());
  session = store.current_session_json();
  EXPECT_EQ(session["state"], "collecting") << "uT samples of two gains are one field's";
  EXPECT_EQ(session["samples"], 120);
  EXPECT_TRUE(session["gain_code"].is_null()) << "of no one gain: " << session.dump();
}

// A calibration in counts applies to counts of its own sensitivity only: two gains of one chip
// are refused with both named and the field's factor, one gain (or a chip's two codes of one
// sensitivity, which no chip has) is not, and a gain not known on either side says nothing.
TEST(CountsGain, OnlyCountsOfKnownDifferentGainsAreAMismatch) {
  using magcal::daemon::counts_gain;
  using magcal::daemon::counts_gain_mismatch;
  using magcal::daemon::result_counts_gain;
  const auto gain1 = counts_gain("counts", "hmc5883l", 1);
  const auto gain5 = counts_gain("counts", "hmc5883l", 5);
  ASSERT_TRUE(gain1 && gain5);
  const auto why = counts_gain_mismatch(gain1, gain5, "the samples of session S");
  ASSERT_TRUE(why);
  EXPECT_EQ(*why,
            "fitted in counts at gain code 1 of the hmc5883l (±1.3 Ga, 1090 LSB/G) and the "
            "samples of session S are at gain code 5 (±4.7 Ga, 390 LSB/G): a count is a field "
            "only at its gain, and the same field reads 0.358 times the counts at the samples' "
            "gain");
  // Gains 1 and 2 are 1.33 times apart: under the 2x a field check catches.
  EXPECT_TRUE(counts_gain_mismatch(gain1, counts_gain("counts", "hmc5883l", 2), "x"));
  EXPECT_FALSE(counts_gain_mismatch(gain5, gain5, "x"));
  EXPECT_FALSE(counts_gain_mismatch(gain1, std::nullopt, "x"));
  EXPECT_FALSE(counts_gain_mismatch(std::nullopt, gain5, "x"));
  // Another chip is named beside its gain.
  const auto qmc = counts_gain("counts", "qmc5883l", 0);
  ASSERT_TRUE(qmc);
  EXPECT_NE(counts_gain_mismatch(gain1, qmc, "x")
                ->find("x are at gain code 0 of the qmc5883l "
                       "(±2 Ga, 12000 LSB/G)"),
            std::string::npos);

  // No gain: a physical unit (each frame converted by its own), no gain code, no chip, a code
  // the chip has not.
  EXPECT_FALSE(counts_gain("uT", "hmc5883l", 1));
  EXPECT_FALSE(counts_gain("counts", "hmc5883l", std::nullopt));
  EXPECT_FALSE(counts_gain("counts", "", 1));
  EXPECT_FALSE(counts_gain("counts", "qmc5883l", 2));
  EXPECT_FALSE(counts_gain("counts", "hmc5883l", 8));

  // A result names its gain by "units", "chip" and "gain_code"; one stored before fits recorded
  // it, or with a null gain (a session of no one gain), has none.
  nlohmann::json result = {{"units", "counts"}, {"chip", "hmc5883l"}, {"gain_code", 5}};
  ASSERT_TRUE(result_counts_gain(result));
  EXPECT_EQ(result_counts_gain(result)->gain_code, 5);
  result["gain_code"] = nullptr;
  EXPECT_FALSE(result_counts_gain(result));
  result.erase("gain_code");
  EXPECT_FALSE(result_counts_gain(result));
  for (const nlohmann::json& code :
       {nlohmann::json(-1), nlohmann::json(300), nlohmann::json("5"), nlohmann::json(1.5)}) {
    result["gain_code"] = code;
    EXPECT_FALSE(result_counts_gain(result)) << code;
  }
  EXPECT_FALSE(result_counts_gain({{"units", "uT"}, {"chip", "hmc5883l"}, {"gain_code", 5}}));
}

// Once a fit's coverage is the session's, the session shows that figure as it is — later
// samples do not add regions of their own beside it — until the next fit's; auto-stop reads it.
TEST(Session, AFitsCoverageIsTheSessionsAsItIsAndDrivesAutoStop) {
  const auto t0 = Session::Clock::now();
  Session session;
  session.collecting = true;
  session.started_steady = t0;
  session.auto_stop_coverage = 0.9;
  const auto count = [](const Eigen::Vector3d&) {};
  // An ellipsoid: the spiral stretched 2x along x, so raw directions around its centre and
  // calibrated ones fall in different regions.
  auto spiral = ring(2000);
  for (auto& sample : spiral) sample.x = 2 * (sample.x + 60) - 60;
  const auto slice = [&](std::size_t from, std::size_t to) {
    return std::vector<magcal::protocol::Sample>(spiral.begin() + static_cast<long>(from),
                                                 spiral.begin() + static_cast<long>(to));
  };
  EXPECT_FALSE(session.add(slice(0, 600), t0, count));
  EXPECT_FALSE(session.tick(t0 + std::chrono::milliseconds(500)));
  EXPECT_EQ(session.to_json()["coverage"]["source"], "estimate");
  // The true calibration of the stretched spiral; the "fit" saw its first 600 samples.
  Eigen::Matrix3d K = Eigen::Vector3d(1.0 / 400, 1.0 / 200, 1.0 / 200).asDiagonal();
  const Eigen::Vector3d b(-60, -200, -40);
  std::vector<Eigen::Vector3d> all;
  for (const auto& s : spiral) all.emplace_back(s.x, s.y, s.z);
  const std::vector<Eigen::Vector3d> first(all.begin(), all.begin() + 600);
  const auto fitted = magcal::fit::compute_coverage(first, b, K);
  session.adopt_fit_coverage(fitted.hit);
  EXPECT_EQ(session.hit, fitted.hit);
  EXPECT_EQ(session.to_json()["coverage"]["source"], "live_fit");
  EXPECT_LT(session.coverage_fraction(), 0.9);
  // More samples, and the session still shows the fit's figure: no auto-stop on a count the
  // fit did not make.
  EXPECT_FALSE(session.add(slice(600, 2000), t0 + std::chrono::milliseconds(600), count));
  EXPECT_FALSE(session.tick(t0 + std::chrono::milliseconds(1000)));
  EXPECT_EQ(session.hit, fitted.hit);
  // The next fit, of all of them, stops it at the next tick.
  const auto whole = magcal::fit::compute_coverage(all, b, K);
  ASSERT_GE(whole.fraction, 0.9);
  session.adopt_fit_coverage(whole.hit);
  EXPECT_EQ(session.tick(t0 + std::chrono::milliseconds(1500)), StopReason::coverage);
  EXPECT_EQ(session.hit, whole.hit);
  // A stored result's coverage then replaces the session's, bit for bit.
  nlohmann::json result = {{"units", "uT"},
                           {"coverage", {{"hit", std::string(100, '0')}}},
                           {"samples", {{"total", 2000}}}};
  result["coverage"]["hit"] = std::string(37, '1') + std::string(63, '0');
  EXPECT_TRUE(session.adopt_result_coverage(result));
  EXPECT_EQ(session.to_json()["coverage"]["hit"], result["coverage"]["hit"]);
  EXPECT_EQ(session.to_json()["coverage"]["fraction"], 0.37);
  EXPECT_EQ(session.to_json()["coverage"]["source"], "result");
  EXPECT_FALSE(session.adopt_result_coverage({{"coverage", {{"hit", "01"}}}}));
  EXPECT_FALSE(session.adopt_result_coverage(nlohmann::json::array()));
  EXPECT_EQ(session.regions_hit, 37);
}

// The session's rules need no files: limits, coverage, rate and its JSON.
TEST(Session, LimitsCoverageAndRateWithoutAnyFile) {
  const auto t0 = Session::Clock::now();
  Session session;
  session.id = "20260101-000000-1";
  session.collecting = true;
  session.started_steady = t0;
  session.max_samples = 1000;
  session.auto_stop_coverage = 0.5;
  std::size_t seen = 0;
  const auto count = [&](const Eigen::Vector3d&) { ++seen; };
  // One spiral from the south pole up, fed in slices: first a cap (little coverage), then most
  // of the sphere.
  const auto spiral = ring(1000);
  const auto slice = [&](std::size_t from, std::size_t to) {
    return std::vector<magcal::protocol::Sample>(spiral.begin() + static_cast<long>(from),
                                                 spiral.begin() + static_cast<long>(to));
  };
  EXPECT_FALSE(session.add(slice(0, 100), t0 + std::chrono::milliseconds(100), count));
  EXPECT_FALSE(session.tick(t0 + std::chrono::milliseconds(500)));
  EXPECT_FALSE(session.add(slice(100, 200), t0 + std::chrono::milliseconds(900), count));
  EXPECT_FALSE(session.tick(t0 + std::chrono::milliseconds(1000)));
  EXPECT_NEAR(session.rate_hz, 199 / 0.8, 1e-9)
      << "the 199 samples after the first, over the 0.8 s from its arrival to the latest";
  const double cap = session.coverage_fraction();
  EXPECT_GT(cap, 0.0);
  EXPECT_LT(cap, 0.5);
  EXPECT_FALSE(session.add(slice(200, 900), t0 + std::chrono::milliseconds(1100), count));
  EXPECT_EQ(session.tick(t0 + std::chrono::milliseconds(1500)), StopReason::coverage);
  EXPECT_GT(session.coverage_fraction(), cap);
  EXPECT_EQ(session.add(ring(500), t0 + std::chrono::milliseconds(1600), count),
            StopReason::max_samples);
  EXPECT_EQ(session.sample_count, 1000u);
  EXPECT_EQ(seen, 1000u);
  session.stop(StopReason::max_samples, t0 + std::chrono::seconds(2));
  const auto json = session.to_json();
  EXPECT_EQ(json["state"], "stopped");
  EXPECT_EQ(json["stop_reason"], "max_samples");
  EXPECT_EQ(json["samples"], 1000);
  // The 1000th sample came at 1.6 s: the stop at 2 s does not dilute the rate.
  EXPECT_EQ(json["rate_hz"], 666.0);
  EXPECT_GE(json["coverage"]["fraction"].get<double>(), 0.5);

  Session timed;
  timed.collecting = true;
  timed.started_steady = t0;
  timed.duration_s = 1.5;
  EXPECT_FALSE(timed.add(ring(10), t0 + std::chrono::seconds(1), count));
  EXPECT_EQ(timed.add(ring(10), t0 + std::chrono::seconds(2), count), StopReason::duration);
  Session idle;
  idle.started_steady = t0;
  idle.duration_s = 0.1;
  EXPECT_FALSE(idle.tick(t0 + std::chrono::seconds(5))) << "a stopped session has no limits";
}

namespace {

// Every field session.json holds, compared one by one (Session has no ==).
void expect_same_session(const Session& back, const Session& s) {
  EXPECT_EQ(back.id, s.id);
  EXPECT_EQ(back.number, s.number);
  EXPECT_EQ(back.label, s.label);
  EXPECT_EQ(back.collecting, s.collecting);
  EXPECT_EQ(back.started_at, s.started_at);
  EXPECT_EQ(back.stopped_at, s.stopped_at);
  EXPECT_EQ(back.stop_reason, s.stop_reason);
  EXPECT_EQ(back.max_samples, s.max_samples);
  EXPECT_EQ(back.duration_s, s.duration_s);
  EXPECT_EQ(back.auto_stop_coverage, s.auto_stop_coverage);
  EXPECT_EQ(back.rate_hz, s.rate_hz);
  EXPECT_EQ(back.first_sample_at, s.first_sample_at);
  EXPECT_EQ(back.last_sample_at, s.last_sample_at);
  EXPECT_EQ(back.bridge, s.bridge);
  EXPECT_EQ(back.chip, s.chip);
  EXPECT_EQ(back.chip_source, s.chip_source);
  EXPECT_EQ(back.units, s.units);
  EXPECT_EQ(back.gain_code, s.gain_code);
  EXPECT_EQ(back.sample_count, s.sample_count);
  EXPECT_EQ(back.unwritten, s.unwritten);
  EXPECT_EQ(back.hit, s.hit);
  EXPECT_EQ(back.regions_hit, s.regions_hit);
}

}  // namespace

// session.json's layout is Session's both ways: what to_file_json writes, from_json reads back
// as the same session, for every stop reason and chip source, and with every optional unset.
TEST(Session, FromJsonReadsBackEveryFieldToFileJsonWrote) {
  Session s;
  s.id = "20260101-100000-7";
  s.number = 7;
  s.started_at = *parse_utc_iso8601("2026-01-01T10:00:05Z");  // later than the id says
  s.stopped_at = *parse_utc_iso8601("2026-01-01T10:01:00Z");
  s.label = "rig 3";
  s.max_samples = 5000;
  s.duration_s = 60.5;
  s.auto_stop_coverage = 0.9;
  s.rate_hz = 74.25;
  // To the millisecond, as the rate is measured between them.
  s.first_sample_at = *parse_utc_iso8601("2026-01-01T10:00:05.125Z");
  s.last_sample_at = *parse_utc_iso8601("2026-01-01T10:00:59.008Z");
  EXPECT_EQ(*s.last_sample_at - *s.first_sample_at, std::chrono::milliseconds(53883));
  s.bridge = {{"path", "/dev/ttyUSB0"}, {"kind", "usb"}, {"usb", nullptr}};
  s.chip = "qmc5883l";
  s.units = "gauss";
  s.gain_code = 1;
  s.sample_count = 1234;
  s.unwritten = UnwrittenSamples{1000, "cannot write samples: No space left on device"};
  for (std::size_t i = 0; i < s.hit.size(); i += 3) s.hit[i] = true;
  s.regions_hit = static_cast<int>(std::count(s.hit.begin(), s.hit.end(), true));
  for (const auto& reason : kStopReasonNames) {
    for (const auto& source : magcal::kChipSourceNames) {
      SCOPED_TRACE(std::string(reason.name) + ", " + source.name);
      s.stop_reason = reason.value;
      s.chip_source = source.value;
      const nlohmann::json saved = s.to_file_json();
      const SessionFromJson read = Session::from_json(nlohmann::json::parse(saved.dump(2)));
      ASSERT_TRUE(read.session) << read.error;
      EXPECT_TRUE(read.ignored.empty());
      expect_same_session(*read.session, s);
      EXPECT_EQ(read.session->to_file_json(), saved);
    }
  }
  Session bare;  // collecting, nothing optional set, no chip
  bare.id = "20260101-100000-8";
  bare.number = 8;
  bare.started_at = *parse_utc_iso8601("2026-01-01T10:00:00Z");
  bare.collecting = true;
  const SessionFromJson read = Session::from_json(bare.to_file_json());
  ASSERT_TRUE(read.session) << read.error;
  expect_same_session(*read.session, bare);
  EXPECT_FALSE(read.session->chip_source.has_value());
  // Every sample written: no record in the file, so a magcald from before it reads the same.
  EXPECT_FALSE(bare.to_file_json().contains("unwritten_samples"));
  EXPECT_FALSE(s.to_json().contains("unwritten_samples"));  // the file's, not the API's
}

// A session's gain code loads when its chip has that code; anything else (a hand edit, a code
// of another chip) loads as unknown, said in words, and a file without one (every file saved
// before it was recorded) as unknown without a word.
TEST(Session, FromJsonLoadsAGainCodeOfItsChipAndAnyOtherAsUnknown) {
  const std::string head = R"({"id": "20261201-120000-1", "state": "stopped", "samples": 9, )";
  const SessionFromJson own =
      Session::from_json(nlohmann::json::parse(head + R"("chip": "qmc5883l", "gain_code": 1})"));
  ASSERT_TRUE(own.session) << own.error;
  EXPECT_EQ(own.session->gain_code, std::optional<std::uint8_t>(1));
  EXPECT_TRUE(own.ignored.empty());
  EXPECT_EQ(own.session->to_json()["gain_code"], 1);
  for (const char* saved :
       {R"("chip": "qmc5883l", "gain_code": 2)", R"("chip": "hmc5883l", "gain_code": 8)",
        R"("chip": "hmc5883l", "gain_code": -1)", R"("chip": "hmc5883l", "gain_code": "5")",
        R"("gain_code": 1)"}) {
    SCOPED_TRACE(saved);
    const SessionFromJson read = Session::from_json(nlohmann::json::parse(head + saved + "}"));
    ASSERT_TRUE(read.session) << read.error;
    EXPECT_FALSE(read.session->gain_code);
    EXPECT_EQ(read.session->sample_count, 9u);
    ASSERT_EQ(read.ignored.size(), 1u);
    EXPECT_NE(read.ignored[0].find("is no gain code of"), std::string::npos) << read.ignored[0];
  }
  for (const char* saved : {R"("chip": "hmc5883l", "gain_code": null)", R"("chip": "hmc5883l")"}) {
    SCOPED_TRACE(saved);
    const SessionFromJson read = Session::from_json(nlohmann::json::parse(head + saved + "}"));
    ASSERT_TRUE(read.session) << read.error;
    EXPECT_FALSE(read.session->gain_code);
    EXPECT_TRUE(read.ignored.empty());
    EXPECT_TRUE(read.session->to_json()["gain_code"].is_null());
  }
}

// A record of unwritten samples that is not one (a hand edit) loads as none, said in words: the
// short file then reads as cut, never as unwritten for a reason nobody gave.
TEST(Session, FromJsonLoadsADamagedUnwrittenRecordAsNone) {
  const std::string head = R"({"id": "20261201-120000-1", "state": "stopped", "samples": 9, )";
  const SessionFromJson good = Session::from_json(nlohmann::json::parse(
      head + R"("unwritten_samples": {"samples_on_disk": 4, "why": "disk full"}})"));
  ASSERT_TRUE(good.session) << good.error;
  EXPECT_EQ(good.session->unwritten, (UnwrittenSamples{4, "disk full"}));
  EXPECT_TRUE(good.ignored.empty());
  for (const char* record : {R"("x")", R"({"samples_on_disk": -4, "why": "disk full"})",
                             R"({"samples_on_disk": 4})", R"({"why": "disk full"})"}) {
    SCOPED_TRACE(record);
    const SessionFromJson read =
        Session::from_json(nlohmann::json::parse(head + R"("unwritten_samples": )" + record + "}"));
    ASSERT_TRUE(read.session) << read.error;
    EXPECT_FALSE(read.session->unwritten);
    EXPECT_EQ(read.session->sample_count, 9u);
    ASSERT_EQ(read.ignored.size(), 1u);
    EXPECT_NE(read.ignored[0].find("unwritten_samples"), std::string::npos) << read.ignored[0];
  }
  const SessionFromJson none =
      Session::from_json(nlohmann::json::parse(head + R"("unwritten_samples": null})"));
  ASSERT_TRUE(none.session);
  EXPECT_FALSE(none.session->unwritten);
  EXPECT_TRUE(none.ignored.empty());
}

// The files older magcalds wrote load as they did: their chip_source by the format they were
// written in, and what they lack (the start time, a coverage of another size) from the id and
// as empty.
TEST(Session, FromJsonReadsTheOlderFormatsTheLoaderAccepts) {
  const std::string id = "20261201-120000-1";
  for (const auto& c : magcal::testing::old_chip_source_cases()) {
    SCOPED_TRACE(c.saved);
    const SessionFromJson read = Session::from_json(
        nlohmann::json::parse(R"({"id": ")" + id + R"(", )" +
                              magcal::testing::old_writer_session_keys() + c.saved + "}"));
    ASSERT_TRUE(read.session) << read.error;
    ASSERT_TRUE(read.session->chip_source);
    EXPECT_STREQ(to_string(*read.session->chip_source), c.shown);
    EXPECT_EQ(read.session->stop_reason, StopReason::requested);
    EXPECT_EQ(read.session->sample_count, 600u);
    EXPECT_EQ(read.session->units, "uT");
    EXPECT_TRUE(read.session->bridge.is_null());
    EXPECT_FALSE(read.session->gain_code) << "not recorded then";
    EXPECT_TRUE(read.ignored.empty());
  }
  // The first writer: no chip, no unit, no limits, a start time that is not one, a coverage of
  // 26 regions.
  const SessionFromJson first = Session::from_json(nlohmann::json::parse(
      R"({"id": ")" + id + R"(", "state": "stopped", "samples": 2, "started_at": "yesterday",
          "coverage": {"hit": "11111111111111111111111111"}})"));
  ASSERT_TRUE(first.session) << first.error;
  EXPECT_EQ(first.session->started_at, parse_session_id(id)->started);
  EXPECT_EQ(first.session->number, 1u);
  EXPECT_TRUE(first.session->chip.empty());
  EXPECT_FALSE(first.session->chip_source);
  EXPECT_FALSE(first.session->max_samples);
  EXPECT_EQ(first.session->regions_hit, 0);
  EXPECT_FALSE(first.session->collecting);
  // A state of no row is taken for collecting (recovered at load) and said.
  const SessionFromJson odd =
      Session::from_json(nlohmann::json::parse(R"({"id": ")" + id + R"(", "state": "paused"})"));
  ASSERT_TRUE(odd.session);
  EXPECT_TRUE(odd.session->collecting);
  ASSERT_EQ(odd.ignored.size(), 1u);
  EXPECT_NE(odd.ignored[0].find("paused"), std::string::npos);
  // No session: a reason, never a half-read one.
  for (const char* text : {R"([1, 2])", R"({"id": "x", "state": "stopped"})",
                           R"({"id": "20261201-120000-1", "state": 3})"}) {
    const SessionFromJson none = Session::from_json(nlohmann::json::parse(text));
    EXPECT_FALSE(none.session) << text;
    EXPECT_FALSE(none.error.empty()) << text;
  }
}

// One session's files written from a job alone, no store: session.json first (the callback then,
// once), samples.csv opened and appended to; a samples.csv deleted while open is found after the
// write, and the job's bytes count as written (the next job rewrites the file from memory).
TEST(SessionFiles, AJobWritesSessionJsonThenSamplesAndFindsADeletedSamplesFile) {
  const TempDir dir("magcald-unit");
  const StateDir state_dir(dir.path());
  ASSERT_FALSE(storage::make_directory({dir.path(), "sessions"}));
  SessionFiles files;
  SyncJob job;
  job.session_id = "20260101-100000-1";
  job.session_file = "{\"id\": \"20260101-100000-1\"}\n";
  job.open_files = true;
  job.samples_header = storage::samples_header("uT");
  job.units = "uT";
  storage::append_sample_line(job.bytes, Eigen::Vector3d(1, 2, 3));
  int saved = 0;
  const SyncOutcome first = write_session_files(state_dir, job, files, [&] { ++saved; });
  EXPECT_TRUE(first.errors.empty()) << testing::PrintToString(first.errors);
  EXPECT_TRUE(first.session_saved);
  EXPECT_EQ(saved, 1);
  EXPECT_EQ(first.written, job.bytes.size());
  EXPECT_FALSE(first.deleted_found);
  EXPECT_TRUE(files.files_ready);
  const fs::path session = dir.path() / "sessions" / job.session_id;
  EXPECT_EQ(read_text(session / "session.json"), *job.session_file);
  EXPECT_EQ(read_text(session / "samples.csv"), job.samples_header + job.bytes);

  fs::remove(session / "samples.csv");
  SyncJob append;
  append.session_id = job.session_id;
  storage::append_sample_line(append.bytes, Eigen::Vector3d(4, 5, 6));
  const SyncOutcome second = write_session_files(state_dir, append, files, [&] { ++saved; });
  EXPECT_EQ(saved, 1) << "no session.json in this job";
  EXPECT_TRUE(second.deleted_found);
  EXPECT_EQ(second.written, append.bytes.size());
  ASSERT_EQ(second.errors.size(), 1u);
  EXPECT_NE(second.errors[0].find("was deleted while open"), std::string::npos);
  EXPECT_TRUE(files.log_deleted);
  EXPECT_FALSE(files.files_ready);
}
