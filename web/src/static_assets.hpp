// The browser page (web/static/*), embedded at build time by web/cmake/embed_static.cmake.
#pragma once

#include <cstddef>
#include <span>
#include <string_view>

namespace magcal::web::detail {

struct StaticAsset {
  const char* name;          // file name under web/static/, e.g. "app.js"
  const char* content_type;  // from the extension
  const unsigned char* data;
  std::size_t size;  // bytes (the array holds one more, a NUL)
};

std::span<const StaticAsset> static_assets();

}  // namespace magcal::web::detail
