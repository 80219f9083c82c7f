// `needlepick bench tracking`: its usage errors name the argument, and --help describes it.
#include <catch2/catch.hpp>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "app/bench_command.h"
#include "app/cli.h"

namespace needlepick::app {
namespace {

/// Runs dispatch() as main() would, capturing stdout.
int run_cli(const std::vector<std::string>& args, nlohmann::json& printed) {
  std::ostringstream captured;
  std::streambuf* old = std::cout.rdbuf(captured.rdbuf());
  const int code = dispatch(bench_commands(), args);
  std::cout.rdbuf(old);
  printed = nlohmann::json::parse(captured.str());
  return code;
}

}  // namespace

TEST_CASE("bench tracking gives usage errors naming the argument", "[app][bench]") {
  const auto usage = [](const std::vector<std::string>& extra, const std::string& named) {
    std::vector<std::string> args{"bench", "tracking"};
    args.insert(args.end(), extra.begin(), extra.end());
    nlohmann::json printed;
    INFO(named);
    CHECK(run_cli(args, printed) == 2);
    CHECK(printed["error"]["code"] == "usage");
    CHECK_THAT(printed["error"]["message"].get<std::string>(), Catch::Contains(named));
  };
  usage({"--frames", "ten"}, "--frames");
  usage({"--frames", "1"}, "--frames");
  usage({"--seed", "-3"}, "--seed");
  usage({"--resolution", "640by480"}, "--resolution");
  usage({"--resolution", "4000x3000"}, "--resolution");
  usage({"--peers", "csrt,goturn"}, "--peers");
  usage({"--peers", ""}, "--peers");
  usage({"--threads", "0"}, "--threads");
  usage({"--peer-box-px", "1000"}, "--peer-box-px");
  usage({"--peer-box-px", "a"}, "--peer-box-px");
  usage({"--bogus", "1"}, "--bogus");

  nlohmann::json help;
  CHECK(run_cli({"bench", "tracking", "--help"}, help) == 0);
  CHECK_THAT(help["help"]["usage"].get<std::string>(), Catch::Contains("--resolution WxH"));
}

}  // namespace needlepick::app
