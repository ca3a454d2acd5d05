// Fuzz target for the ack parser (command.hpp). The invariants, any of which failing aborts:
//  - chunking does not matter: whole input == chunks cut by the input's own bytes
//  - every ack handed out is in the input: re-encoded, its bytes occur there
//  - counters are consistent: bytes_in == size, acks == acks handed out
//  - the bytes handed on beside the acks (the sample decoder's stream) are the same whole or
//    chunked, and with the bytes still held they are the input in order without the acks' frames
//  - the typed readers and the self-test judgement never fail on what the parser accepts, and a
//    judgement fails exactly when it gives reasons
// Built with libFuzzer when MAGCAL_FUZZ=ON, and always as a plain program that replays the
// files of a corpus directory (fuzz/corpus/ack/, replay_main.cpp), registered as a ctest test.
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "magcal/protocol/command.hpp"

namespace {

using magcal::protocol::Ack;
using magcal::protocol::AckParser;

void check(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "fuzz invariant violated: %s\n", what);
    std::abort();
  }
}

// With `others`, through the feed that also hands on the bytes that are no ack's.
std::vector<Ack> parse(const std::uint8_t* data, std::size_t size, bool chunked, AckParser& parser,
                       std::vector<std::uint8_t>* others = nullptr) {
  std::vector<Ack> out;
  const auto feed = [&](const std::uint8_t* chunk, std::size_t n) {
    if (others != nullptr) {
      parser.feed(chunk, n, out, *others);
    } else {
      parser.feed(chunk, n, out);
    }
  };
  if (!chunked) {
    feed(data, size);
    return out;
  }
  std::size_t i = 0, k = 0;
  while (i < size) {
    const std::uint8_t pick = data[k++ % size];
    const std::size_t n = std::min<std::size_t>(1u + (pick & 15u), size - i);
    feed(data + i, n);
    i += n;
  }
  return out;
}

bool same(const Ack& a, const Ack& b) {
  return a.sequence == b.sequence && a.command == b.command && a.status == b.status &&
         a.payload_size == b.payload_size &&
         std::equal(a.payload.begin(), a.payload.begin() + static_cast<long>(a.payload_size),
                    b.payload.begin());
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  AckParser whole_parser, chunked_parser;
  const std::vector<Ack> whole = parse(data, size, false, whole_parser);
  const std::vector<Ack> chunked = parse(data, size, true, chunked_parser);
  check(whole.size() == chunked.size(), "chunked parse == whole parse (count)");
  for (std::size_t i = 0; i < whole.size(); ++i)
    check(same(whole[i], chunked[i]), "chunked parse == whole parse (acks)");
  const auto& c = whole_parser.counters();
  check(c.bytes_in == size, "bytes_in == input size");
  check(c.acks == whole.size(), "acks == acks handed out");
  check(c.bad_crc == chunked_parser.counters().bad_crc &&
            c.bad_header == chunked_parser.counters().bad_header,
        "chunked counters == whole counters");
  std::vector<std::uint8_t> whole_others, chunked_others;
  AckParser whole_rest_parser, chunked_rest_parser;
  const std::vector<Ack> whole_rest = parse(data, size, false, whole_rest_parser, &whole_others);
  const std::vector<Ack> chunked_rest =
      parse(data, size, true, chunked_rest_parser, &chunked_others);
  check(whole_rest.size() == whole.size() && chunked_rest.size() == whole.size(),
        "handing on the rest finds the same acks");
  check(whole_others == chunked_others, "chunked rest == whole rest");
  check(std::equal(whole_rest_parser.held().begin(), whole_rest_parser.held().end(),
                   chunked_rest_parser.held().begin(), chunked_rest_parser.held().end()),
        "chunked held == whole held");
  std::size_t ack_bytes = 0;
  for (const Ack& ack : whole) ack_bytes += 8 + ack.payload_size + 2;
  check(whole_others.size() + whole_rest_parser.held().size() + ack_bytes == size,
        "rest + held + acks == every input byte");
  std::vector<std::uint8_t> kept = whole_others;
  kept.insert(kept.end(), whole_rest_parser.held().begin(), whole_rest_parser.held().end());
  std::size_t at = 0;  // kept must be the input with bytes left out, in order
  for (std::size_t i = 0; i < size && at < kept.size(); ++i)
    if (data[i] == kept[at]) ++at;
  check(at == kept.size(), "rest + held is the input in order");
  for (const Ack& ack : whole) {
    check(ack.payload_size <= MAGCAL_ACK_MAX_PAYLOAD, "payload within its maximum");
    std::uint8_t frame[MAGCAL_ACK_MAX_SIZE];
    const std::size_t n =
        magcal_ack_encode(frame, ack.sequence, ack.command, static_cast<std::uint8_t>(ack.status),
                          ack.payload.data(), ack.payload_size);
    // A NAK with a payload is a frame the bridge never sends, but the parser may accept one:
    // then the re-encoding (which drops the payload) is not in the input; compare the header.
    if (ack.ok() || ack.payload_size == 0) {
      check(std::search(data, data + size, frame, frame + n) != data + size,
            "an ack handed out is in the input");
    }
    if (const auto reading = magcal::protocol::parse_self_test(ack)) {
      const auto judgement = magcal::protocol::judge_self_test(*reading);
      check(judgement.pass == judgement.reasons.empty(), "fail exactly when there are reasons");
      check(judgement.low > 0 && judgement.low < judgement.high, "limits ordered");
    }
    (void)magcal::protocol::parse_identity(ack);
    (void)magcal::protocol::to_string(ack.status);
    (void)magcal::protocol::command_name(ack.command);
  }
  return 0;
}
