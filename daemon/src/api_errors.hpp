// magcald's own replies: json_reply() for an answer, and the error codes ({"error": {"code",
// "message"}}) in one table: the routes name a code by its enum, and web/API.md documents every row
// (daemon_unit_test compares them). The refusals' codes are their tables' (fit/src/codes.cpp,
// report/), the HTTP layer's (UNAUTHORIZED, NOT_FOUND, ...) web/'s.
#pragma once

#include <string>
#include <utility>

#include <nlohmann/json.hpp>

#include "magcal/enum_names.hpp"
#include "magcal/web/service.hpp"

namespace magcal::daemon {

enum class ApiError {
  bad_request,          // a body, key or query value the route does not take
  bad_format,           // ?format= names no export
  no_result,            // no stored fit (of that session)
  no_session,           // no session yet (or none to fit or verify)
  no_such_session,      // the id names no session
  already_collecting,   // POST /start while one collects
  not_collecting,       // POST /stop while none collects
  collecting,           // /device/config while a session collects
  samples_unavailable,  // a session's samples.csv is missing, unreadable or short
  units_unavailable,    // the stored samples cannot be converted to the asked unit
  unsupported_value,    // a rate or range the chip lacks
  not_supported,        // a text device or a bridge without commands
  bridge_error,         // the bridge answered a command with an error
  device_unavailable,   // the device is not connected
  no_sensor,            // no sensor answers the bridge
  bridge_timeout,       // the bridge did not answer in time
};

inline constexpr EnumName<ApiError> kApiErrorNames[] = {
    {ApiError::bad_request, "BAD_REQUEST"},
    {ApiError::bad_format, "BAD_FORMAT"},
    {ApiError::no_result, "NO_RESULT"},
    {ApiError::no_session, "NO_SESSION"},
    {ApiError::no_such_session, "NO_SUCH_SESSION"},
    {ApiError::already_collecting, "ALREADY_COLLECTING"},
    {ApiError::not_collecting, "NOT_COLLECTING"},
    {ApiError::collecting, "COLLECTING"},
    {ApiError::samples_unavailable, "SAMPLES_UNAVAILABLE"},
    {ApiError::units_unavailable, "UNITS_UNAVAILABLE"},
    {ApiError::unsupported_value, "UNSUPPORTED_VALUE"},
    {ApiError::not_supported, "NOT_SUPPORTED"},
    {ApiError::bridge_error, "BRIDGE_ERROR"},
    {ApiError::device_unavailable, "DEVICE_UNAVAILABLE"},
    {ApiError::no_sensor, "NO_SENSOR"},
    {ApiError::bridge_timeout, "BRIDGE_TIMEOUT"},
};

// A reply of `status` carrying `body`, for the routes' answers that are not errors.
inline web::Reply json_reply(int status, nlohmann::json body) {
  web::Reply reply;
  reply.status = status;
  reply.body = std::move(body);
  return reply;
}

// The reply of `status` with the code's spelling and `message`.
inline web::Reply api_error(int status, ApiError code, const std::string& message) {
  return web::error_reply(status, name_of(kApiErrorNames, code, "ERROR"), message);
}

}  // namespace magcal::daemon
