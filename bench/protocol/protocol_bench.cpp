// Decoding speed per format, in bytes/s (Google Benchmark prints it as MB/s or GB/s). The
// streams come from the simulator: clean, and with 5 % corrupt + 5 % garbage.
#include <benchmark/benchmark.h>

#include <vector>

#include "magcal/protocol/decoder.hpp"
#include "magcal/sim/simulator.hpp"

namespace {

using magcal::protocol::Format;

std::vector<std::uint8_t> stream_of(Format format, bool faults) {
  magcal::sim::SimOptions options;
  options.format = format;
  if (faults) options.faults = magcal::sim::parse_faults("corrupt=0.05,garbage=0.05");
  magcal::sim::BridgeSimulator simulator(options);
  std::vector<std::uint8_t> bytes;
  while (bytes.size() < (8u << 20)) simulator.next_frame(bytes);  // 8 MiB
  return bytes;
}

// args: format, decoder format (auto or the same), faults, chunk bytes
void BM_Decode(benchmark::State& state) {
  const auto format = static_cast<Format>(state.range(0));
  const bool automatic = state.range(1) != 0;
  const bool faults = state.range(2) != 0;
  const auto chunk = static_cast<std::size_t>(state.range(3));
  const std::vector<std::uint8_t> bytes = stream_of(format, faults);
  magcal::protocol::DecoderOptions options;
  options.format = automatic ? Format::automatic : format;
  std::vector<magcal::protocol::Sample> samples;
  samples.reserve(bytes.size() / 8);
  std::size_t decoded = 0;
  for (auto _ : state) {
    auto decoder = magcal::protocol::make_decoder(options);
    samples.clear();
    for (std::size_t i = 0; i < bytes.size(); i += chunk) {
      if (samples.size() > (1u << 16)) samples.clear();  // what a caller does after handing on
      decoder->feed(bytes.data() + i, std::min(chunk, bytes.size() - i), samples);
    }
    decoded = decoder->counters().frames_ok;
    benchmark::DoNotOptimize(samples.data());
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) *
                          static_cast<std::int64_t>(bytes.size()));
  state.counters["frames_ok"] = static_cast<double>(decoded);
  state.SetLabel(std::string(magcal::protocol::to_string(format)) + (automatic ? " via auto" : "") +
                 (faults ? " faults" : " clean") + " chunk " + std::to_string(chunk));
}

void Args(benchmark::internal::Benchmark* b) {
  for (Format f : {Format::binary, Format::ascii, Format::motioncal}) {
    const auto format = static_cast<std::int64_t>(f);
    b->Args({format, 0, 0, 1 << 20});
    b->Args({format, 0, 1, 1 << 20});
    b->Args({format, 0, 0, 64});  // small reads, as from a serial port
    b->Args({format, 1, 0, 1 << 20});
  }
  b->Unit(benchmark::kMillisecond);
}

BENCHMARK(BM_Decode)->Apply(Args);

}  // namespace

BENCHMARK_MAIN();
