// The errors the HTTP layer itself answers (the daemon's own codes come on top): one row each,
// with its status, its code as web/API.md's error table writes it and the message of a reply
// that has nothing more specific to say. web/src/ answers with these rows only.
#pragma once

#include <cstddef>
#include <string_view>

namespace magcal::web {

enum class HttpError {
  bad_request,
  bad_json,
  bad_body,
  unauthorized,
  forbidden,
  not_found,
  method_not_allowed,
  request_timeout,
  length_required,
  payload_too_large,
  uri_too_long,
  unsupported_media_type,
  headers_too_large,
  internal,
  busy,
  too_many_streams,
  too_many_downloads,
};

struct HttpErrorRow {
  HttpError error;
  int status;
  std::string_view code;
  std::string_view message;  // when the reply has nothing more specific to say
};

// The first row of a status is the one a reply of that status alone gets (default_error).
inline constexpr HttpErrorRow kHttpErrors[] = {
    {HttpError::bad_request, 400, "BAD_REQUEST", "malformed request"},
    {HttpError::bad_json, 400, "BAD_JSON", "request body is not JSON"},
    {HttpError::bad_body, 400, "BAD_BODY", "request body must be a JSON object"},
    {HttpError::unauthorized, 401, "UNAUTHORIZED", "missing or wrong bearer token"},
    {HttpError::forbidden, 403, "FORBIDDEN", "forbidden"},
    {HttpError::not_found, 404, "NOT_FOUND", "no such resource"},
    {HttpError::method_not_allowed, 405, "METHOD_NOT_ALLOWED", "method not allowed"},
    {HttpError::request_timeout, 408, "REQUEST_TIMEOUT", "request not received in time"},
    {HttpError::length_required, 411, "LENGTH_REQUIRED", "a request body needs Content-Length"},
    {HttpError::payload_too_large, 413, "PAYLOAD_TOO_LARGE", "request body too large"},
    {HttpError::uri_too_long, 414, "URI_TOO_LONG", "request line too long"},
    {HttpError::unsupported_media_type, 415, "UNSUPPORTED_MEDIA_TYPE",
     "unsupported request body encoding"},
    {HttpError::headers_too_large, 431, "HEADERS_TOO_LARGE", "request headers too large"},
    {HttpError::internal, 500, "INTERNAL", "internal error"},
    {HttpError::busy, 503, "BUSY", "server busy, retry"},
    {HttpError::too_many_streams, 503, "TOO_MANY_STREAMS", "too many /events streams"},
    {HttpError::too_many_downloads, 503, "TOO_MANY_DOWNLOADS", "too many downloads"},
};

constexpr const HttpErrorRow& http_error(HttpError error) {
  for (const HttpErrorRow& row : kHttpErrors)
    if (row.error == error) return row;
  return kHttpErrors[0];  // unreachable: every enumerator has a row (checked below)
}

// The row a reply of `status` gets when nothing else names its error: the status's first row;
// for a status of no row, INTERNAL from 500 on, else BAD_REQUEST.
constexpr const HttpErrorRow& default_error(int status) {
  for (const HttpErrorRow& row : kHttpErrors)
    if (row.status == status) return row;
  return http_error(status >= 500 ? HttpError::internal : HttpError::bad_request);
}

namespace detail {
constexpr bool every_error_has_its_row() {
  std::size_t index = 0;
  for (const HttpErrorRow& row : kHttpErrors)
    if (static_cast<std::size_t>(row.error) != index++) return false;
  return index == static_cast<std::size_t>(HttpError::too_many_downloads) + 1;
}
static_assert(every_error_has_its_row(), "kHttpErrors: one row per HttpError, in enum order");
}  // namespace detail

}  // namespace magcal::web
