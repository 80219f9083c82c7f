// `needlepick run` brings up the robot named by config — the in-process simulator by default,
// and, changing only the backend section, a dVRK behind sawSocketStreamer (here the standalone
// firmware_sim over loopback UDP, its streamers sending to the ports needlepick binds) — then
// serves the API, prints its URL line, and exits 0 on SIGTERM. With the dvrk backend it refuses,
// naming the cause, a streamer that lacks what it needs, an arm nobody powers and homes (no
// system streamer), and a dVRK that does not answer.
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <catch2/catch.hpp>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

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

std::uint16_t free_udp_port() {
  const needlepick::testing::UdpTestPeer probe;  // bound to 127.0.0.1:0, released at return
  return probe.port();
}

std::filesystem::path temp_path(const std::string& stem) {
  static int counter = 0;
  return std::filesystem::temp_directory_path() /
         ("needlepick_" + stem + "_" + std::to_string(::getpid()) + "_" +
          std::to_string(counter++) + ".json");
}

/// A copy of a sawSocketStreamer configuration (C comments allowed) that sends to `port`.
std::filesystem::path write_streamer_config(const std::filesystem::path& source,
                                            std::uint16_t port) {
  std::ifstream in(source);
  REQUIRE(in.good());
  std::stringstream text;
  text << in.rdbuf();
  nlohmann::json cfg = nlohmann::json::parse(text.str(), nullptr, false, /*ignore_comments=*/true);
  REQUIRE(cfg.is_object());
  cfg["port"] = std::to_string(port);  // upstream writes the port as a string
  const auto path = temp_path("streamer");
  std::ofstream(path) << cfg.dump(2);
  return path;
}

const std::filesystem::path kDvrkConfigDir = std::filesystem::path(NEEDLEPICK_CONFIG_DIR) / "dvrk";

/// A `dvrk` system config: the arm streamer sends to 127.0.0.1:arm_port, the system streamer to
/// 127.0.0.1:system_port (0: none, the operator powers and homes the arm).
std::filesystem::path write_dvrk_config(std::uint16_t arm_port, std::uint16_t system_port,
                                        double timeout_s) {
  nlohmann::json dvrk = {{"arm_listen", "127.0.0.1:" + std::to_string(arm_port)},
                         {"streamer_host", "127.0.0.1"},
                         {"stale_after_s", 0.05}};
  if (system_port != 0) dvrk["system_listen"] = "127.0.0.1:" + std::to_string(system_port);
  nlohmann::json cfg = {
      {"$schema", "schemas/system.schema.json"},
      {"version", 1},
      {"robot", {{"kinematics", std::string(NEEDLEPICK_CONFIG_DIR) + "/robot/psm_lnd400006.json"}}},
      {"calibration",
       {{"stereo", std::string(NEEDLEPICK_CONFIG_DIR) + "/calibration/stereo.yaml"},
        {"X_EW", std::string(NEEDLEPICK_CONFIG_DIR) + "/calibration/X_EW.yaml"},
        {"X_RW", std::string(NEEDLEPICK_CONFIG_DIR) + "/calibration/X_RW.yaml"},
        {"image_size_px", {640, 480}}}},
      {"robot_io", {{"backend", "dvrk"}, {"bringup_timeout_s", timeout_s}, {"dvrk", dvrk}}}};
  const auto path = temp_path("dvrk_config");
  std::ofstream(path) << cfg.dump(2);
  return path;
}

/// firmware_sim with the given streamer configuration files (already sending to their ports).
std::unique_ptr<needlepick::testing::ChildProcess> start_firmware_sim(
    const std::filesystem::path& arm_streamer, const std::filesystem::path& system_streamer) {
  std::vector<std::string> args = {"--streamer-config", arm_streamer.string()};
  if (!system_streamer.empty()) {
    args.push_back("--system-streamer-config");
    args.push_back(system_streamer.string());
  }
  return std::make_unique<needlepick::testing::ChildProcess>(
      std::string(NEEDLEPICK_BIN_DIR) + "/firmware_sim", args);
}

/// SIGTERM to firmware_sim, exit code 0, and its one-line JSON summary.
nlohmann::json stop_firmware_sim(needlepick::testing::ChildProcess& sim) {
  REQUIRE(sim.terminate() == 0);
  const nlohmann::json summary = nlohmann::json::parse(sim.stdout_text(), nullptr, false);
  INFO("firmware_sim stdout: " << sim.stdout_text());
  REQUIRE(summary.is_object());
  REQUIRE(summary.contains("datagrams_received"));
  return summary;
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
  // As on a dVRK: the arm and system streamers send to the ports needlepick binds.
  const std::uint16_t arm_port = free_udp_port();
  std::uint16_t system_port = free_udp_port();
  while (system_port == arm_port) system_port = free_udp_port();
  const auto arm_streamer = write_streamer_config(kDvrkConfigDir / "streamer-PSM1.json", arm_port);
  const auto system_streamer =
      write_streamer_config(kDvrkConfigDir / "streamer-system.json", system_port);
  const auto sim = start_firmware_sim(arm_streamer, system_streamer);
  const auto config = write_dvrk_config(arm_port, system_port, 30.0);
  needlepick::testing::ChildProcess p(std::string(NEEDLEPICK_BIN_DIR) + "/needlepick",
                                      {"run", "--config", config.string(), "--listen",
                                       "127.0.0.1:0", "--token", "integration-token"});
  const nlohmann::json line = start_run(p);
  for (const auto& f : {config, arm_streamer, system_streamer}) std::filesystem::remove(f);
  INFO(line.dump());
  REQUIRE(!line.contains("error"));
  CHECK(line["backend"] == "dvrk");
  REQUIRE(line.contains("bringup_s"));
  CHECK(line["bringup_s"].is_number());
  CHECK(line["bringup_s"].get<double>() >= 0.0);
  const auto [code, body] = http_get(port_of(line), "/api/status");
  REQUIRE(code == 200);
  const nlohmann::json status = nlohmann::json::parse(body);
  CHECK(status["operating_state"]["state"] == "ENABLED");
  CHECK(status["operating_state"]["is_homed"] == true);
  CHECK(status["robot_stale"] == false);
  CHECK(status["robot_link_problem"].is_null());
  CHECK(status["measured_js"]["position"][2].get<double>() == Approx(0.05).margin(0.002));
  WARN("run with the dvrk backend: the arm powered and homed through the system streamer in "
       << line["bringup_s"].get<double>() << " s (" << line["bringup_retries"]
       << " repeated commands)");
  CHECK(p.terminate() == 0);
  const nlohmann::json summary = stop_firmware_sim(*sim);
  INFO(summary.dump());
  CHECK(summary["system_commands"].get<std::uint64_t>() >= 2);  // power_on and home
  CHECK(summary["datagrams_rejected"].get<std::uint64_t>() == 0);
}

TEST_CASE("run refuses the upstream PSM1 example streamer and names what to add",
          "[integration][run]") {
  // tests/data/dvrk/streamerPSM1-upstream.json: no setpoint_js, no local/measured_cp, and
  // operating_state only as an event. needlepick must say so and send nothing at all.
  const std::uint16_t arm_port = free_udp_port();
  std::uint16_t system_port = free_udp_port();
  while (system_port == arm_port) system_port = free_udp_port();
  const auto arm_streamer = write_streamer_config(
      std::filesystem::path(NEEDLEPICK_SOURCE_DIR) / "tests/data/dvrk/streamerPSM1-upstream.json",
      arm_port);
  const auto system_streamer =
      write_streamer_config(kDvrkConfigDir / "streamer-system.json", system_port);
  const auto sim = start_firmware_sim(arm_streamer, system_streamer);
  const auto config = write_dvrk_config(arm_port, system_port, 30.0);  // a backstop
  const Run r = run_needlepick("run --config " + config.string() + " --listen 127.0.0.1:0");
  for (const auto& f : {config, arm_streamer, system_streamer}) std::filesystem::remove(f);
  INFO(r.out.dump());
  CHECK(r.exit_code == 1);
  CHECK(r.out["error"]["code"] == "robot_link");
  const std::string message = r.out["error"]["message"].get<std::string>();
  CHECK_THAT(message, Catch::Contains("setpoint_js"));
  CHECK_THAT(message, Catch::Contains("local/measured_cp"));
  CHECK_THAT(message, Catch::Contains("operating_state"));
  CHECK_THAT(message, Catch::Contains("read-commands"));
  const nlohmann::json summary = stop_firmware_sim(*sim);
  INFO(summary.dump());
  CHECK(summary["datagrams_received"].get<std::uint64_t>() == 0);
  CHECK(summary["datagrams_sent"].get<std::uint64_t>() > 0);
}

TEST_CASE("run without a system streamer waits for the operator", "[integration][run]") {
  // No system_listen: needlepick cannot power or home the arm (the arm's state_command string
  // cannot pass through the streamer), so it waits for the operator, then gives up saying why.
  const std::uint16_t arm_port = free_udp_port();
  const auto arm_streamer = write_streamer_config(kDvrkConfigDir / "streamer-PSM1.json", arm_port);
  const auto sim = start_firmware_sim(arm_streamer, {});
  const auto config = write_dvrk_config(arm_port, 0, 1.5);
  const Run r = run_needlepick("run --config " + config.string() + " --listen 127.0.0.1:0");
  for (const auto& f : {config, arm_streamer}) std::filesystem::remove(f);
  INFO(r.out.dump());
  CHECK(r.exit_code == 1);
  CHECK(r.out["error"]["code"] == "unavailable");
  const std::string message = r.out["error"]["message"].get<std::string>();
  CHECK_THAT(message, Catch::Contains("dVRK console"));
  CHECK_THAT(message, Catch::Contains("DISABLED"));
  const nlohmann::json summary = stop_firmware_sim(*sim);
  INFO(summary.dump());
  CHECK(summary["system_commands"].get<std::uint64_t>() == 0);
  CHECK(summary["servo_jp_executed"].get<std::uint64_t>() == 0);
  CHECK(summary["state_commands_ignored"].get<std::uint64_t>() == 0);
  CHECK(summary["datagrams_rejected"].get<std::uint64_t>() == 0);
}

TEST_CASE("run refuses to start when the dVRK does not answer", "[integration][run]") {
  std::uint16_t port = 0;
  {
    const needlepick::testing::UdpTestPeer probe;  // a free port: no streamer sends to it
    port = probe.port();
  }
  // docs/dvrk.md: nothing arrives on arm_listen -> "robot bring-up failed: no state from the
  // dvrk robot within … s" (unavailable).
  const auto config = write_dvrk_config(port, 0, 0.3);
  const Run r = run_needlepick("run --config " + config.string() + " --listen 127.0.0.1:0");
  std::filesystem::remove(config);
  CHECK(r.exit_code == 1);
  CHECK(r.out["error"]["code"] == "unavailable");
  CHECK_THAT(r.out["error"]["message"].get<std::string>(), Catch::Contains("no state"));
}
