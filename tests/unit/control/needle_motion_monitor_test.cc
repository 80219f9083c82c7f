// Moved-needle detection: far from the tool the needle pose is compared with the plan's, near
// it the triangulated markers; only a displacement that persists over frames counts.
#include <catch2/catch.hpp>

#include "control/needle_motion_monitor.h"

using namespace needlepick;
using namespace needlepick::control;

namespace {

Pose monitor_X_RE() {
  Pose X = Pose::Identity();
  X.linear() = Eigen::AngleAxisd(2.5, Vector3(0.2, 1.0, 0.3).normalized()).toRotationMatrix();
  X.translation() = Vector3(0.05, 0.03, -0.02);
  return X;
}

/// A tracked needle at X_EN with all markers triangulated, each shifted by `shift_E[i]`.
PerceptionOutput seen(const NeedleModel& needle, const Pose& X_EN, Timestamp stamp,
                      const std::array<Vector3, kMarkerCount>& shift_E = {
                          Vector3::Zero(), Vector3::Zero(), Vector3::Zero()}) {
  PerceptionOutput p;
  p.capture_stamp = stamp;
  p.needle.state = NeedleTrackState::kTracked;
  p.needle.X_EN = X_EN;
  for (const MarkerId id : kAllMarkers) {
    Marker3d& m = p.markers_E[index_of(id)];
    m.valid = true;
    m.p_E = X_EN * needle.marker_N(id) + shift_E[index_of(id)];
  }
  return p;
}

struct MonitorFixture {
  NeedleModel needle;
  StationarityConfig config;
  Pose X_RE = monitor_X_RE();
  Pose X_EN = Pose::Identity();
  NeedleMotionMonitor monitor{needle, config, X_RE};
  Timestamp t = from_seconds(2.0);

  MonitorFixture() {
    X_EN.translation() = Vector3(0.0, 0.01, 0.12);
    const PerceptionOutput at_plan = seen(needle, X_EN, t);
    monitor.arm(at_plan, X_RE * (X_EN * needle.marker_N(MarkerId::kMiddle)));
  }
  Vector3 p_R_mid() const { return monitor.p_R_mid_at_plan(); }
  /// A tool tip this far above the needle's middle marker.
  Vector3 tip_R(double distance_m) const { return p_R_mid() + Vector3(0.0, 0.0, distance_m); }
  /// Steps `frames` new frames of `p_at(t)`; the answers in order.
  template <class F>
  std::vector<bool> run(int frames, bool en_route, const Vector3& p_R_tip, F p_at) {
    std::vector<bool> answers;
    for (int k = 0; k < frames; ++k) {
      t += from_seconds(0.04);
      answers.push_back(monitor.moved(p_at(t), en_route, p_R_tip));
    }
    return answers;
  }
};

}  // namespace

TEST_CASE("needle motion: far from the tool, a pose moved for three frames counts",
          "[control][needle_motion]") {
  MonitorFixture f;
  Pose moved = f.X_EN;
  moved.translation().x() += 2.0 * f.config.replan_motion_m;
  const auto answers =
      f.run(3, true, f.tip_R(0.03), [&](Timestamp t) { return seen(f.needle, moved, t); });
  CHECK(answers == std::vector<bool>{false, false, true});
  // The same frame again repeats the answer, another frame at the plan's pose clears it.
  CHECK(f.monitor.moved(seen(f.needle, moved, f.t), true, f.tip_R(0.03)));
  CHECK_FALSE(
      f.run(1, true, f.tip_R(0.03), [&](Timestamp t) { return seen(f.needle, f.X_EN, t); }).back());
}

TEST_CASE("needle motion: an interrupted displacement starts counting again",
          "[control][needle_motion]") {
  MonitorFixture f;
  Pose moved = f.X_EN;
  moved.translation().y() += 2.0 * f.config.replan_motion_m;
  int k = 0;
  const auto answers = f.run(6, true, f.tip_R(0.03), [&](Timestamp t) {
    return seen(f.needle, ++k == 3 ? f.X_EN : moved, t);
  });
  CHECK(answers == std::vector<bool>{false, false, false, false, false, true});
}

TEST_CASE("needle motion: near the tool, markers decide, and two must have moved",
          "[control][needle_motion]") {
  MonitorFixture f;
  const double far_m = 2.5 * NeedleMotionMonitor::kMovedNearTool_m;
  const Vector3 shift(0.0, far_m, 0.0);

  SECTION("one marker shifted (a jaw covering its band) is no motion") {
    const auto answers = f.run(5, false, f.tip_R(0.005), [&](Timestamp t) {
      return seen(f.needle, f.X_EN, t, {Vector3::Zero(), shift, Vector3::Zero()});
    });
    CHECK(answers == std::vector<bool>(5, false));
  }
  SECTION("two markers shifted by several band lengths are") {
    const auto answers = f.run(3, false, f.tip_R(0.005), [&](Timestamp t) {
      return seen(f.needle, f.X_EN, t, {shift, shift, Vector3::Zero()});
    });
    CHECK(answers == std::vector<bool>{false, false, true});
  }
  SECTION("markers within kMovedNearTool_m are not") {
    const Vector3 small(0.0, 0.5 * NeedleMotionMonitor::kMovedNearTool_m, 0.0);
    const auto answers = f.run(4, false, f.tip_R(0.005), [&](Timestamp t) {
      return seen(f.needle, f.X_EN, t, {small, small, small});
    });
    CHECK(answers == std::vector<bool>(4, false));
  }
}

TEST_CASE("needle motion: en route but with the tool near the needle, markers decide",
          "[control][needle_motion]") {
  // A pose shifted by more than replan_motion_m while the markers stay within
  // kMovedNearTool_m (an estimate pulled by partly covered bands).
  MonitorFixture f;
  Pose shifted = f.X_EN;
  shifted.translation().z() += 3.0 * f.config.replan_motion_m;
  const auto p_at = [&](Timestamp t) {
    PerceptionOutput p = seen(f.needle, f.X_EN, t);
    p.needle.X_EN = shifted;
    return p;
  };
  const double near_m = 0.5 * NeedleMotionMonitor::kToolNear_m;
  CHECK(f.run(4, true, f.tip_R(near_m), p_at) == std::vector<bool>(4, false));
  const double far_m = 2.0 * NeedleMotionMonitor::kToolNear_m;
  CHECK(f.run(3, true, f.tip_R(far_m), p_at) == std::vector<bool>{false, false, true});
}
