// Query parameters against the route table: one a route does not take is refused with a 400
// naming it and what the route takes, before the service is asked, and web/API.md's route list
// names exactly the table's routes and parameters.
#include <regex>
#include <set>
#include <sstream>

#include "magcal/web/http_errors.hpp"
#include "magcal/web/routes.hpp"
#include "markdown.hpp"
#include "text_files.hpp"
#include "web_test_support.hpp"

namespace magcal::web::test {
namespace {

class HttpQueryTest : public ::testing::Test {
 protected:
  RecordingService service;
};

// A misspelt parameter used to be dropped, and `?fromat=px4` answered the result JSON.
TEST_F(HttpQueryTest, AnUnknownQueryParameterIsRefusedNamingTheOnesTheRouteTakes) {
  RunningServer server(service, {});
  const struct {
    std::string method, target, named, takes;
  } cases[] = {
      {"GET", "/result?formt=c", "'formt'", "GET /result takes format, driver, external, orient"},
      {"GET", "/result?fromat=px4", "'fromat'", "takes format, driver, external, orient"},
      {"GET", "/sessions/s1/result?format=c&drvier=qmc5883l", "'drvier'",
       "GET /sessions/{id}/result takes format, driver, external, orient"},
      {"GET", "/samples?frm=5", "'frm'", "GET /samples takes from"},
      {"GET", "/results?sinse=3", "'sinse'", "GET /results takes since"},
      {"GET", "/status?x=1", "'x'", "GET /status takes none"},
      {"POST", "/start?label=bench", "'label'", "POST /start takes none"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.target);
    const HttpReply reply = http(server.port(), c.method, c.target);
    EXPECT_EQ(reply.status, 400) << reply.body;
    EXPECT_NE(reply.body.find("unknown query parameter " + c.named), std::string::npos)
        << reply.body;
    EXPECT_NE(reply.body.find(c.takes), std::string::npos) << reply.body;
  }
  EXPECT_TRUE(service.calls().empty()) << "a refused request reached the service";
}

TEST_F(HttpQueryTest, TheParametersARouteTakesAreServedAndThePageTakesAny) {
  RunningServer server(service, {});
  for (const std::string target : {"/samples?from=0", "/result?format=c", "/status",
                                   "/?max_points=500", "/static/api.js?v=2"}) {
    SCOPED_TRACE(target);
    EXPECT_EQ(http(server.port(), "GET", target).status, 200);
  }
}

std::string api_md() {
  return magcal::testing::read_text(MAGCAL_API_MD);
}

using RouteKeys = std::set<std::string>;  // "GET /result?driver&external&format&orient"

std::string route_key(const std::string& method, const std::string& path,
                      std::set<std::string> params, bool any) {
  std::string key = method + " " + path;
  if (any) return key + "?*";
  char sep = '?';
  for (const std::string& param : params) {
    key += sep + param;
    sep = '&';
  }
  return key;
}

// The routes of API.md's table: its rows' first cells, each a list of `METHOD /path[?a=X&b=Y]`
// routes; a row that says "any query parameters" takes any.
RouteKeys documented_routes(const std::string& doc) {
  RouteKeys keys;
  const std::regex row(R"(^\| (`(GET|POST) [^|]*) \|(.*)$)");
  const std::regex route(R"(`(GET|POST) (/[^`\[]*)(?:\[\?([^\]]*)\])?`)");
  std::istringstream lines(doc);
  for (std::string line; std::getline(lines, line);) {
    std::smatch m;
    if (!std::regex_match(line, m, row)) continue;
    const std::string cell = m[1];
    const bool any = m[3].str().find("any query parameters") != std::string::npos;
    for (std::sregex_iterator it(cell.begin(), cell.end(), route), end; it != end; ++it) {
      std::set<std::string> params;
      const std::string query = (*it)[3];
      std::istringstream pairs(query);
      for (std::string pair; std::getline(pairs, pair, '&');)
        params.insert(pair.substr(0, pair.find('=')));
      keys.insert(route_key((*it)[1], (*it)[2], params, any));
    }
  }
  return keys;
}

TEST(ApiDoc, TheRouteListNamesEveryRouteAndTheQueryParametersItTakes) {
  RouteKeys served;
  for (const RouteInfo& info : route_table())
    served.insert(route_key(info.method, info.path, {info.params.begin(), info.params.end()},
                            info.any_params));
  const RouteKeys documented = documented_routes(api_md());
  ASSERT_FALSE(documented.empty()) << "no route rows found in " << MAGCAL_API_MD;
  for (const std::string& key : served)
    EXPECT_TRUE(documented.count(key)) << "web/API.md does not list " << key;
  for (const std::string& key : documented)
    EXPECT_TRUE(served.count(key)) << "web/API.md lists " << key << ", which is not served";
}

// The layer's error table and API.md's are the same rows: each status and code, neither more.
TEST(ApiDoc, TheErrorTableListsEachErrorOfTheLayerWithItsStatus) {
  std::set<std::string> served;
  for (const HttpErrorRow& row : kHttpErrors)
    served.insert(std::to_string(row.status) + " `" + std::string(row.code) + "`");
  std::set<std::string> documented;
  for (const auto& cells : magcal::testing::table_rows(api_md(), "| status | code | when |")) {
    ASSERT_GE(cells.size(), 2U);
    documented.insert(cells[0] + " " + cells[1]);
  }
  ASSERT_FALSE(documented.empty()) << "no error table in " << MAGCAL_API_MD;
  for (const std::string& error : served)
    EXPECT_TRUE(documented.count(error)) << "web/API.md's error table has no " << error;
  for (const std::string& error : documented)
    EXPECT_TRUE(served.count(error)) << "web/API.md lists " << error << ", which is not sent";
}

}  // namespace
}  // namespace magcal::web::test
