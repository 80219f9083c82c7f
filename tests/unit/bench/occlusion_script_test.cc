// The tracking benchmark's occlusion script: its seeded schedule of episodes and where it puts
// the instrument, parked beside the needle or over the target marker's line of sight.
#include <catch2/catch.hpp>
#include <cmath>

#include "bench/occlusion_script.h"

namespace needlepick::bench {
namespace {

/// The markers 9 mm apart across the view at 80 mm depth; up is -y in E (image up).
const std::array<Vector3, kMarkerCount> kMarkers_E = {
    Vector3(-0.009, 0.0, 0.08), Vector3(0.0, 0.0, 0.08), Vector3(0.009, 0.0, 0.08)};
const Vector3 kUp_E(0.0, -1.0, 0.0);
const Vector3 kRcm_E(0.0, -0.12, 0.0);

/// Distance of the point `p` from the camera's line of sight through `target` (E's origin is the
/// camera).
double from_line_of_sight_m(const Vector3& p, const Vector3& target) {
  const Vector3 u = target.normalized();
  return (p - p.dot(u) * u).norm();
}

/// The tool's axis point: the wrist point moved back along the shaft (towards the RCM).
Vector3 axis_point(const Vector3& wrist_E) {
  return wrist_E - 0.006 * (wrist_E - kRcm_E).normalized();
}

}  // namespace

TEST_CASE("the occlusion script's schedule is seeded and spaced as documented",
          "[bench][occlusion]") {
  const double duration_s = 30.0;
  const OcclusionScript script(true, 7, duration_s);
  const auto& episodes = script.episodes();
  REQUIRE(episodes.size() >= 9);
  REQUIRE(episodes.size() <= 15);
  CHECK(episodes.front().t_start_s >= 1.0);
  CHECK(episodes.front().t_start_s < 2.0);
  for (std::size_t i = 0; i < episodes.size(); ++i) {
    const OcclusionEpisode& e = episodes[i];
    INFO("episode " << i);
    CHECK(e.t_start_s < duration_s);
    CHECK(e.dwell_s >= 0.3);
    CHECK(e.dwell_s <= 1.0);
    CHECK(e.target < kMarkerCount);
    CHECK(e.depth_m >= 0.015);
    CHECK(e.depth_m <= 0.030);
    if (i > 0) {
      const double gap_s = e.t_start_s - episodes[i - 1].t_start_s;
      CHECK(gap_s >= 2.0);
      CHECK(gap_s <= 3.0);
    }
  }
  CHECK(script.episodes_started_before(0.5) == 0);
  CHECK(script.episodes_started_before(duration_s) == episodes.size());
  CHECK(script.schedule_json(duration_s).size() == episodes.size());
  CHECK(script.schedule_json(duration_s)[0]["target"].is_string());

  const OcclusionScript again(true, 7, duration_s);
  REQUIRE(again.episodes().size() == episodes.size());
  CHECK(again.episodes().back().t_start_s == episodes.back().t_start_s);
  CHECK(again.side() == script.side());
  const OcclusionScript other(true, 8, duration_s);
  CHECK(other.episodes().front().t_start_s != episodes.front().t_start_s);

  const OcclusionScript disabled(false, 7, duration_s);
  CHECK(disabled.episodes().empty());
  CHECK(disabled.side() == script.side());
}

TEST_CASE("the instrument parks beside the needle and dwells over the target marker",
          "[bench][occlusion]") {
  const OcclusionScript script(true, 3, 20.0);
  const OcclusionEpisode& e = script.episodes().front();
  const Vector3& target = kMarkers_E[e.target];

  const Vector3 parked = axis_point(script.wrist_E(0.5, kMarkers_E, kUp_E, kRcm_E));
  // Parked 40 mm to the side, 15 mm up: well clear of every marker's line of sight.
  for (const Vector3& p : kMarkers_E) CHECK(from_line_of_sight_m(parked, p) > 0.025);
  const OcclusionScript disabled(false, 3, 20.0);
  const Vector3 never_moves =
      disabled.wrist_E(e.t_start_s + 0.25 + 0.5 * e.dwell_s, kMarkers_E, kUp_E, kRcm_E);
  CHECK((axis_point(never_moves) - parked).norm() < 1e-9);

  // Mid-dwell: in front of the needle at the episode's depth, on the target's line of sight to
  // within the drift and the depth's foreshortening.
  const Vector3 dwelling =
      axis_point(script.wrist_E(e.t_start_s + 0.25 + 0.5 * e.dwell_s, kMarkers_E, kUp_E, kRcm_E));
  CHECK(from_line_of_sight_m(dwelling, target) < 0.004);
  CHECK(dwelling.z() < target.z() - 0.010);
  CHECK(dwelling.z() > 0.0);
  // After the retreat it is parked again.
  const Vector3 back = axis_point(script.wrist_E(e.end_s() + 0.01, kMarkers_E, kUp_E, kRcm_E));
  CHECK((back - parked).norm() < 1e-9);
}

}  // namespace needlepick::bench
