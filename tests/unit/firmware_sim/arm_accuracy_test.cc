#include "firmware_sim/arm/arm_accuracy.h"

#include <catch2/catch.hpp>
#include <stdexcept>

#include "arm_test_support.h"
#include "firmware_sim/world/scene_config.h"

using namespace needlepick;
using namespace needlepick::sim_arm;
using namespace needlepick::sim_world;
using namespace needlepick::sim_arm::test;

namespace {

const SceneConfig& shipped_scene() {
  static const SceneConfig scene = load_scene_config(shipped().scene_file);
  return scene;
}

nlohmann::json measure(const FirmwareSimConfig& config, int poses, std::uint64_t seed) {
  ArmAccuracyOptions options;
  options.poses = poses;
  options.seed = seed;
  return measure_arm_accuracy(config, shipped_scene(), options);
}

}  // namespace

TEST_CASE("The accuracy check reports the tip error of the realistic arm",
          "[firmware_sim][arm][accuracy]") {
  const nlohmann::json r = measure(shipped(), 8, 1);
  for (const char* key : {"tip_error_mm", "before_registration_mm", "hysteresis_loop_width_mm"}) {
    INFO(key);
    REQUIRE(r.contains(key));
    for (const char* stat : {"mean", "median", "p95", "max"}) {
      INFO(stat);
      REQUIRE(r[key].contains(stat));
      CHECK(r[key][stat].get<double>() >= 0.0);
    }
    CHECK(r[key]["median"].get<double>() <= r[key]["p95"].get<double>() + 1e-12);
    CHECK(r[key]["p95"].get<double>() <= r[key]["max"].get<double>() + 1e-12);
  }
  REQUIRE(r.contains("bias_mm"));
  REQUIRE(r.contains("config"));
  CHECK(r["config"]["arm_error"]["arm_seed"] == shipped().arm.error.arm_seed);
  CHECK(r["poses"]["measured"].get<int>() + r["poses"]["unreachable_skipped"].get<int>() == 8);
  CHECK(r["poses"]["points"] == 2 * r["poses"]["measured"].get<int>());
  // Millimetres of error, as a dVRK (Hwang et al. 2020: 2.96 mm mean uncalibrated); a least-
  // squares registration of every point can only lower the RMS, and leaves no mean bias.
  const double before = r["before_registration_mm"]["mean"].get<double>();
  const double after = r["tip_error_mm"]["mean"].get<double>();
  CHECK(before > 0.3);
  CHECK(before < 10.0);
  CHECK(after > 0.1);
  CHECK(after <= before * 1.05);
  for (const char* axis : {"x", "y", "z"}) CHECK(std::abs(r["bias_mm"][axis].get<double>()) < 1e-6);
  // The backlash shows: the same commanded pose from opposite sides is well apart.
  CHECK(r["hysteresis_loop_width_mm"]["mean"].get<double>() > 0.3);
}

TEST_CASE("The accuracy check of the ideal arm finds no error and only the PID's deadband",
          "[firmware_sim][arm][accuracy]") {
  FirmwareSimConfig ideal = shipped();
  make_ideal(ideal);
  const nlohmann::json r = measure(ideal, 5, 1);
  CHECK(r["before_registration_mm"]["max"].get<double>() < 0.02);
  CHECK(r["tip_error_mm"]["max"].get<double>() < 0.02);
  // What is left of the loop is the PID's own: at rest Coulomb friction holds each joint within
  // f_c / K_p of its setpoint, on the side it came from (insertion 0.3 N / 6000 N/m = 50 µm, so
  // a 0.1 mm loop at most along the shaft).
  CHECK(r["hysteresis_loop_width_mm"]["max"].get<double>() < 0.15);
}

TEST_CASE("The measured error belongs to the arm: same across trial seeds, not across arms",
          "[firmware_sim][arm][accuracy]") {
  const double a1 = measure(shipped(), 5, 1)["before_registration_mm"]["mean"].get<double>();
  const double a2 = measure(shipped(), 5, 2)["before_registration_mm"]["mean"].get<double>();
  // Trial seeds change only the encoder noise and the friction-limited settling (micrometres).
  CHECK(a1 == Approx(a2).margin(0.02));
  FirmwareSimConfig other = shipped();
  other.arm.error.arm_seed += 1;
  const double b1 = measure(other, 5, 1)["before_registration_mm"]["mean"].get<double>();
  CHECK(std::abs(b1 - a1) > 0.05);
}

TEST_CASE("The accuracy check refuses fewer than three poses", "[firmware_sim][arm][accuracy]") {
  CHECK_THROWS_AS(measure(shipped(), 2, 1), std::invalid_argument);
}
