// Everything of ours that touches cpp-httplib's internals, in one place. ConnectionServer owns
// the sockets and the threads (see connection_server.hpp for why) and uses httplib only to parse
// requests and write responses. 0.11.x has no public API for that, so this class reaches two
// protected members of httplib::Server:
//  - process_request(Stream&, bool close_connection, bool& connection_closed, setup): serves one
//    request on a stream (its signature changed in later releases);
//  - svr_sock_: httplib's chunked content writer (our /events) loops only while it holds a valid
//    socket, so it is set to our listener and reset to end those loops on stop;
//  - Response::content_provider_ (public, but undocumented): whether a reply is streamed;
//  - the Request handlers see as const is process_request's own local, which
//    reply_closes_connection writes to.
// web/CMakeLists.txt accepts only the httplib versions this was tested with; on an upgrade,
// this file is what to port.
#pragma once

#include <functional>

#include <httplib.h>

namespace magcal::web::detail {

class HttplibCore : public httplib::Server {
 protected:
  using SetupRequest = std::function<void(httplib::Request&)>;

  // Reads one request from `stream`, routes it and writes the reply. False when no request could
  // be read (EOF, error) or the reply could not be written. `client_closes` is set when the
  // request asked to close.
  bool serve_one_request(httplib::Stream& stream, bool last, bool& client_closes,
                         const SetupRequest& setup) {
    return process_request(stream, last, client_closes, setup);
  }
  // Chunked replies keep going while this holds a socket.
  void chunked_replies_may_run(socket_t listener) { svr_sock_ = listener; }
  void end_chunked_replies() { svr_sock_ = INVALID_SOCKET; }
};

// httplib writes "Connection: close" instead of its "Keep-Alive: timeout=..." only when the
// request asked to close (write_response_core reads the request's Connection header, after every
// handler), so a reply after which we close makes the request ask. Setting the header on the
// response instead would send both.
inline void reply_closes_connection(const httplib::Request& req) {
  auto& own = const_cast<httplib::Request&>(req);  // process_request's local, never const
  own.headers.erase("Connection");
  own.set_header("Connection", "close");
}

inline bool reply_is_streamed(const httplib::Response& res) {
  return static_cast<bool>(res.content_provider_);
}

}  // namespace magcal::web::detail
