// The headers every reply carries, the ones the connection layer writes itself included: the
// API's JSON is not to be sniffed into a page, kept by a cache, or sent on with a Referer.
#pragma once

#include <string_view>

namespace magcal::web::detail {

struct HeaderField {
  std::string_view name;
  std::string_view value;
};

inline constexpr HeaderField kSecurityHeaders[] = {
    {"X-Content-Type-Options", "nosniff"},
    {"Cache-Control", "no-store"},
    {"Referrer-Policy", "no-referrer"},
};

}  // namespace magcal::web::detail
