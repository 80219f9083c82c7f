// `needlepick run` brings up the robot named by config: the in-process simulator by default,
// and — changing only the backend line — a dVRK behind sawSocketStreamer, here the standalone
// firmware_sim over loopback UDP.
#include <sys/wait.h>

#include <array>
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

}  // namespace

TEST_CASE("run brings up the default simulated robot", "[integration][run]") {
  const Run r = run_needlepick("run");
  REQUIRE(r.exit_code == 0);
  CHECK(r.out["robot_io"]["backend"] == "sim");
  CHECK(r.out["robot_io"]["state"]["operating_state"]["state"] == "ENABLED");
  CHECK(r.out["robot_io"]["state"]["operating_state"]["is_homed"] == true);
  CHECK(r.out["robot_io"]["homed_after_s"].get<double>() > 0.0);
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
  const Run r = run_needlepick("run --config " + config.string());
  std::filesystem::remove(config);
  REQUIRE(r.exit_code == 0);
  CHECK(r.out["robot_io"]["backend"] == "dvrk");
  CHECK(r.out["robot_io"]["state"]["operating_state"]["state"] == "ENABLED");
  CHECK(r.out["robot_io"]["state"]["operating_state"]["is_homed"] == true);
  CHECK(r.out["robot_io"]["state"]["measured_js"]["position"][2].get<double>() ==
        Approx(0.05).margin(0.002));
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
