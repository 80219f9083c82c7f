// The tool loop's correction δ_R: first sighting, filtering, the gates that refuse a sighting,
// the lapse of an old correction, and the band prediction it feeds back.
#include <catch2/catch.hpp>

#include "control/tool_correction.h"
#include "control_test_support.h"

using namespace needlepick;
using namespace needlepick::control;
using namespace needlepick::control::testing;

namespace {

const JointPositions kQ{0.05, -0.1, 0.13, 0.2, 0.1, -0.1};

Pose tool_loop_X_RE() {
  Pose X = Pose::Identity();
  X.linear() = Eigen::AngleAxisd(0.7, Vector3(1.0, 2.0, -0.5).normalized()).toRotationMatrix();
  X.translation() = Vector3(0.02, -0.05, 0.04);
  return X;
}

/// The band seen where the kinematics put it for `q`, shifted by `delta_R` (true − kinematic).
ToolMarkerObservation seen_band(const ToolCorrection& c, const JointPositions& q,
                                const Vector3& delta_R) {
  ToolMarkerObservation tool;
  tool.found = true;
  tool.p_E = tool_loop_X_RE().inverse() * (c.tool_band_Rk(q) + delta_R);
  return tool;
}

PerceptionOutput frame_at(Timestamp stamp) {
  PerceptionOutput p;
  p.capture_stamp = stamp;
  return p;
}

}  // namespace

TEST_CASE("tool correction: the first sighting is taken, later ones are filtered",
          "[control][tool_loop]") {
  ToolLoopConfig config;
  config.filter_gain = 0.25;
  ToolCorrection c(psm_model(), config, tool_loop_X_RE());
  CHECK_FALSE(c.valid());
  CHECK(c.delta_R() == Vector3::Zero());
  Timestamp t = from_seconds(1.0);
  const Vector3 d1(0.002, -0.001, 0.003);
  PerceptionOutput frame = frame_at(t);
  ToolMarkerObservation tool = seen_band(c, kQ, d1);
  REQUIRE(c.update(t, &tool, &frame, kQ));
  CHECK(c.valid());
  CHECK((c.delta_R() - d1).norm() < 1e-12);
  // The band is predicted where it was seen.
  CHECK((c.predicted_tool_band_E(kQ) - tool.p_E).norm() < 1e-12);

  const Vector3 d2(0.006, 0.001, -0.001);
  t += from_seconds(0.04);
  frame = frame_at(t);
  tool = seen_band(c, kQ, d2);
  REQUIRE(c.update(t, &tool, &frame, kQ));
  CHECK((c.delta_R() - (d1 + 0.25 * (d2 - d1))).norm() < 1e-12);
  CHECK(c.observations() == 2);
}

TEST_CASE("tool correction: compares the band at the joints of the frame's capture",
          "[control][tool_loop]") {
  ToolCorrection c(psm_model(), ToolLoopConfig{}, tool_loop_X_RE());
  const Timestamp t = from_seconds(1.0);
  const JointPositions q_capture{0.0, 0.0, 0.12, 0.0, 0.0, 0.0};
  const Vector3 d(0.001, 0.002, 0.0);
  const PerceptionOutput frame = frame_at(t);
  const ToolMarkerObservation tool = seen_band(c, q_capture, d);
  REQUIRE(c.update(t, &tool, &frame, q_capture));
  CHECK((c.delta_R() - d).norm() < 1e-12);
  // The kinematic band moves with the joints, the prediction with it.
  CHECK((c.tool_band_Rk(kQ) - c.tool_band_Rk(q_capture)).norm() > 0.005);
}

TEST_CASE("tool correction: refused sightings leave it unchanged", "[control][tool_loop]") {
  ToolLoopConfig config;
  ToolCorrection c(psm_model(), config, tool_loop_X_RE());
  const Timestamp t = from_seconds(1.0);
  PerceptionOutput frame = frame_at(t);
  ToolMarkerObservation tool = seen_band(c, kQ, Vector3(0.001, 0.0, 0.0));

  SECTION("no sighting, not found, no frame") {
    CHECK_FALSE(c.update(t, nullptr, &frame, kQ));
    tool.found = false;
    CHECK_FALSE(c.update(t, &tool, &frame, kQ));
    tool.found = true;
    CHECK_FALSE(c.update(t, &tool, nullptr, kQ));
  }
  SECTION("a frame older than max_frame_age_s") {
    frame = frame_at(t - from_seconds(config.max_frame_age_s + 0.01));
    CHECK_FALSE(c.update(t, &tool, &frame, kQ));
  }
  SECTION("a difference beyond max_correction_m") {
    tool = seen_band(c, kQ, Vector3(0.0, 0.0, config.max_correction_m + 0.001));
    CHECK_FALSE(c.update(t, &tool, &frame, kQ));
  }
  SECTION("the tool loop switched off") {
    config.enabled = false;
    ToolCorrection off(psm_model(), config, tool_loop_X_RE());
    CHECK_FALSE(off.update(t, &tool, &frame, kQ));
    CHECK_FALSE(off.valid());
    CHECK(
        (off.predicted_tool_band_E(kQ) - tool_loop_X_RE().inverse() * off.tool_band_Rk(kQ)).norm() <
        1e-15);
  }
  CHECK_FALSE(c.valid());
  CHECK(c.delta_R() == Vector3::Zero());
  CHECK(c.observations() == 0);
}

TEST_CASE("tool correction: lapses when no sighting renewed it within max_age_s",
          "[control][tool_loop]") {
  ToolLoopConfig config;
  ToolCorrection c(psm_model(), config, tool_loop_X_RE());
  Timestamp t = from_seconds(1.0);
  const PerceptionOutput frame = frame_at(t);
  const ToolMarkerObservation tool = seen_band(c, kQ, Vector3(0.0, 0.003, 0.0));
  REQUIRE(c.update(t, &tool, &frame, kQ));
  t += from_seconds(config.max_age_s * 0.9);
  CHECK_FALSE(c.update(t, nullptr, nullptr, kQ));
  CHECK(c.valid());
  t += from_seconds(config.max_age_s * 0.2);
  CHECK_FALSE(c.update(t, nullptr, nullptr, kQ));
  CHECK_FALSE(c.valid());
  CHECK(c.delta_R() == Vector3::Zero());
}
