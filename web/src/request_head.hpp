// Reading a request head as received, before httplib parses it. httplib 0.11.4 drops a header
// line with an empty value and compares some values exactly, so what decides how a request is
// framed and whether its connection stays open is read here, from the raw bytes, by both the
// poll thread (which holds a request until its body is in) and the router.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "magcal/web/http_errors.hpp"

namespace magcal::web::detail {

// Calls f(line) for each header line of a request head (the request line and the blank line
// that ends the head excluded), its CRLF cut off. Lone LFs never get here (the stream refuses
// them), so lines are split at LF and a CR before it is dropped.
template <typename F>
void for_each_header_line(std::string_view head, F&& f) {
  std::size_t end = head.find('\n');  // past the request line
  while (end != std::string_view::npos) {
    const std::size_t start = end + 1;
    end = head.find('\n', start);
    std::string_view line = head.substr(start, end == std::string_view::npos ? end : end - start);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (line.empty()) return;  // the blank line that ends the headers
    f(line);
  }
}

bool equal_ignoring_case(std::string_view a, std::string_view b);

// Every value of the header `name` (case-insensitive) in the head, spaces and tabs around it
// trimmed, empty ones included.
std::vector<std::string_view> header_values(std::string_view head, std::string_view name);

// How a request's body is framed, decided from its head alone (before any body byte is read).
struct BodyFraming {
  std::optional<HttpError> error;  // none: acceptable
  std::string message;
  std::size_t length = 0;  // body bytes to read
};
BodyFraming body_framing(std::string_view head, std::size_t max_body_bytes);

// The client asks for the connection to be closed after this reply: a "close" option in
// Connection, or HTTP/1.0 without "keep-alive" (options are case-insensitive, RFC 9110 §7.6.1).
bool asks_to_close(std::string_view head);

// The request waits for "100 Continue" before it sends its body.
bool expects_continue(std::string_view head);

}  // namespace magcal::web::detail
