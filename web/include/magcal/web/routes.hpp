// The routes the HTTP layer serves and the query parameters each takes, from the one table the
// server routes by (web/src/http_server.cpp), for a test to hold web/API.md's list against.
#pragma once

#include <string>
#include <vector>

namespace magcal::web {

struct RouteInfo {
  std::string method;               // "GET" or "POST"
  std::string path;                 // as web/API.md writes it: "/sessions/{id}/result"
  std::vector<std::string> params;  // the query parameters taken; any other is a 400
  bool any_params = false;          // the page and its files: the page reads its own address
};

std::vector<RouteInfo> route_table();

}  // namespace magcal::web
