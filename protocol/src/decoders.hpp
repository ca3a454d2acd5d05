// Internal: the concrete decoders behind make_decoder().
#pragma once

#include <memory>

#include "magcal/protocol/decoder.hpp"

namespace magcal::protocol::detail {

std::unique_ptr<Decoder> make_binary_decoder(const DecoderOptions& options);
std::unique_ptr<Decoder> make_ascii_decoder(const DecoderOptions& options);
std::unique_ptr<Decoder> make_motioncal_decoder(const DecoderOptions& options);
std::unique_ptr<Decoder> make_auto_decoder(const DecoderOptions& options);

}  // namespace magcal::protocol::detail
