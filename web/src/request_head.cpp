#include "request_head.hpp"

#include <algorithm>
#include <cctype>

namespace magcal::web::detail {
namespace {

std::string_view trimmed(std::string_view text) {
  while (!text.empty() && (text.front() == ' ' || text.front() == '\t')) text.remove_prefix(1);
  while (!text.empty() && (text.back() == ' ' || text.back() == '\t')) text.remove_suffix(1);
  return text;
}

std::string_view request_line(std::string_view head) {
  std::string_view line = head.substr(0, head.find('\n'));
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  return line;
}

// Whether a comma-separated header value list holds `option` (case-insensitive).
bool has_option(const std::vector<std::string_view>& values, std::string_view option) {
  for (std::string_view value : values) {
    while (!value.empty()) {
      const std::size_t comma = value.find(',');
      if (equal_ignoring_case(trimmed(value.substr(0, comma)), option)) return true;
      if (comma == std::string_view::npos) break;
      value.remove_prefix(comma + 1);
    }
  }
  return false;
}

}  // namespace

bool equal_ignoring_case(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           return std::tolower(static_cast<unsigned char>(x)) ==
                  std::tolower(static_cast<unsigned char>(y));
         });
}

std::vector<std::string_view> header_values(std::string_view head, std::string_view name) {
  std::vector<std::string_view> values;
  for_each_header_line(head, [&](std::string_view line) {
    const std::size_t colon = line.find(':');
    if (colon != std::string_view::npos && equal_ignoring_case(line.substr(0, colon), name)) {
      values.push_back(trimmed(line.substr(colon + 1)));
    }
  });
  return values;
}

BodyFraming body_framing(std::string_view head, std::size_t max_body_bytes) {
  if (!header_values(head, "Transfer-Encoding").empty()) {
    // Chunked bodies bypass httplib 0.11.4's size limit; a Content-Length is required instead.
    // Any coding is refused (identity and an empty one too): with both headers a proxy may
    // frame the body otherwise than we do.
    return {HttpError::length_required,
            "a request body with Transfer-Encoding (chunked or any other) is not accepted; send "
            "Content-Length alone",
            0};
  }
  for (const std::string_view encoding : header_values(head, "Content-Encoding")) {
    if (!encoding.empty() && !equal_ignoring_case(encoding, "identity")) {
      return {HttpError::unsupported_media_type, "compressed request bodies are not accepted", 0};
    }
  }
  const std::vector<std::string_view> lengths = header_values(head, "Content-Length");
  if (lengths.empty()) return {};  // no body (RFC 9112 §6.3)
  if (lengths.size() != 1) return {HttpError::bad_request, "more than one Content-Length", 0};
  const std::string_view text = lengths.front();
  if (text.empty() || text.size() > 19 ||
      !std::all_of(text.begin(), text.end(), [](char c) { return c >= '0' && c <= '9'; })) {
    return {HttpError::bad_request, "invalid Content-Length", 0};
  }
  std::size_t length = 0;
  for (char c : text) length = length * 10 + static_cast<std::size_t>(c - '0');
  if (length > max_body_bytes) {
    return {HttpError::payload_too_large,
            "request body of " + std::string(text) + " bytes exceeds the limit of " +
                std::to_string(max_body_bytes) + " bytes",
            0};
  }
  const std::string_view line = request_line(head);
  const std::string_view method = line.substr(0, line.find(' '));
  if (length > 0 && method != "POST") {
    return {HttpError::bad_request, std::string(method) + " requests take no body", 0};
  }
  return {std::nullopt, {}, length};
}

bool asks_to_close(std::string_view head) {
  const std::vector<std::string_view> connection = header_values(head, "Connection");
  if (has_option(connection, "close")) return true;
  return request_line(head).ends_with(" HTTP/1.0") && !has_option(connection, "keep-alive");
}

bool expects_continue(std::string_view head) {
  for (const std::string_view value : header_values(head, "Expect")) {
    if (equal_ignoring_case(value, "100-continue")) return true;
  }
  return false;
}

}  // namespace magcal::web::detail
