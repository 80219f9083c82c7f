// `needlepick run` brings up the robot named by config — the in-process simulator by default,
// and, changing only the backend line, a dVRK behind sawSocketStreamer (here the standalone
// firmware_sim over loopback UDP) — then serves the API, prints its URL line, and exits 0 on
// SIGTERM.
#include <sys/wait.h>

#include <array>
#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <catch2/catch.hpp>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "child_process.h"
#include "udp_test_peer.h"

namespace {

struct Run {
  int exit_code = -1;
  nlohmann::json out;
};

Run run_needlepick(const std::string& args) {
  const std::string cmd = std::string(NEEDLEPICK_BIN_DIR) + "/needlepick " + args + " 2>/dev/null";
  FILE* p = popen(cmd.c_str(), "r");
  REQUIRE(p != nullptr);
  std::string text;
  std::array<char, 4096> buf{};
  std::size_t n = 0;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) text.append(buf.data(), n);
  const int status = pclose(p);
  Run r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = nlohmann::json::parse(text);
  return r;
}

std::filesystem::path write_dvrk_config(std::uint16_t port, double timeout_s) {
  nlohmann::json cfg = {
      {"$schema", "schemas/system.schema.json"},
      {"version", 1},
      {"robot", {{"kinematics", std::string(NEEDLEPICK_CONFIG_DIR) + "/robot/psm_lnd400006.json"}}},
      {"calibration",
       {{"stereo", std::string(NEEDLEPICK_CONFIG_DIR) + "/calibration/stereo.yaml"},
        {"X_EW", std::string(NEEDLEPICK_CONFIG_DIR) + "/calibration/X_EW.yaml"},
        {"X_RW", std::string(NEEDLEPICK_CONFIG_DIR) + "/calibration/X_RW.yaml"},
        {"image_size_px", {640, 480}}}},
      {"robot_io",
       {{"backend", "dvrk"},
        {"bringup_timeout_s", timeout_s},
        {"dvrk", {{"host", "127.0.0.1"}, {"port", port}, {"stale_after_s", 0.05}}}}}};
  const auto path = std::filesystem::temp_directory_path() /
                    ("needlepick_dvrk_" + std::to_string(port) + ".json");
  std::ofstream(path) << cfg.dump(2);
  return path;
}

/// GET `target` from 127.0.0.1:port; returns (status, body).
std::pair<int, std::string> http_get(std::uint16_t port, const std::string& target) {
  namespace beast = boost::beast;
  namespace http = beast::http;
  boost::asio::io_context io;
  beast::tcp_stream stream(io);
  stream.connect(boost::asio::ip::tcp::endpoint(boost::asio::ip::make_address("127.0.0.1"), port));
  http::request<http::empty_body> req{http::verb::get, target, 11};
  req.set(http::field::host, "127.0.0.1:" + std::to_string(port));
  http::write(stream, req);
  beast::flat_buffer buffer;
  http::response<http::string_body> res;
  http::read(stream, buffer, res);
  return {static_cast<int>(res.result_int()), res.body()};
}

/// Starts `needlepick run` with `extra` arguments on a free port; returns its JSON line.
nlohmann::json start_run(needlepick::testing::ChildProcess& p) {
  const std::optional<std::string> line = p.read_line(std::chrono::seconds(60));
  REQUIRE(line.has_value());
  return nlohmann::json::parse(*line);
}

std::uint16_t port_of(const nlohmann::json& line) {
  const std::string listen = line["listen"];
  return static_cast<std::uint16_t>(std::stoi(listen.substr(listen.rfind(':') + 1)));
}

}  // namespace

TEST_CASE("run brings up the default simulated robot and serves until SIGTERM",
          "[integration][run]") {
  needlepick::testing::ChildProcess p(
      std::string(NEEDLEPICK_BIN_DIR) + "/needlepick",
      {"run", "--listen", "127.0.0.1:0", "--token", "integration-token"});
  const nlohmann::json line = start_run(p);
  CHECK(line["backend"] == "sim");
  CHECK(line["url"].get<std::string>().find("#token=integration-token") != std::string::npos);
  const std::uint16_t port = port_of(line);
  CHECK(http_get(port, "/healthz").first == 200);
  const auto [code, body] = http_get(port, "/api/status");
  REQUIRE(code == 200);
  const nlohmann::json status = nlohmann::json::parse(body);
  CHECK(status["operating_state"]["state"] == "ENABLED");
  CHECK(status["operating_state"]["is_homed"] == true);
  CHECK(status["task_state"] == "IDLE");
  CHECK(status["measured_js"]["position"].size() == 6);
  CHECK(p.terminate() == 0);
}

TEST_CASE("run drives firmware_sim through the dvrk backend", "[integration][run]") {
  std::uint16_t port = 0;
  {
    const needlepick::testing::UdpTestPeer probe;
    port = probe.port();
  }
  needlepick::testing::ChildProcess sim(std::string(NEEDLEPICK_BIN_DIR) + "/firmware_sim",
                                        {"--udp", "127.0.0.1:" + std::to_string(port)});
  const auto config = write_dvrk_config(port, 10.0);
  needlepick::testing::ChildProcess p(std::string(NEEDLEPICK_BIN_DIR) + "/needlepick",
                                      {"run", "--config", config.string(), "--listen",
                                       "127.0.0.1:0", "--token", "integration-token"});
  const nlohmann::json line = start_run(p);
  std::filesystem::remove(config);
  CHECK(line["backend"] == "dvrk");
  const auto [code, body] = http_get(port_of(line), "/api/status");
  REQUIRE(code == 200);
  const nlohmann::json status = nlohmann::json::parse(body);
  CHECK(status["operating_state"]["state"] == "ENABLED");
  CHECK(status["operating_state"]["is_homed"] == true);
  CHECK(status["measured_js"]["position"][2].get<double>() == Approx(0.05).margin(0.002));
  CHECK(p.terminate() == 0);
}

TEST_CASE("run refuses to start when the dVRK does not answer", "[integration][run]") {
  std::uint16_t port = 0;
  {
    const needlepick::testing::UdpTestPeer probe;  // nothing listens once it is closed
    port = probe.port();
  }
  const auto config = write_dvrk_config(port, 0.3);
  const Run r = run_needlepick("run --config " + config.string());
  std::filesystem::remove(config);
  CHECK(r.exit_code == 1);
  CHECK(r.out["error"]["code"] == "unavailable");
  CHECK_THAT(r.out["error"]["message"].get<std::string>(), Catch::Contains("no state"));
}
