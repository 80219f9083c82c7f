#include "bench/occlusion_script.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "firmware_sim/world/assistant_motion.h"

namespace needlepick::bench {

OcclusionScript::OcclusionScript(bool enabled, std::uint64_t seed, double duration_s) {
  std::mt19937_64 rng(seed ^ 0x6f63636c7564ULL);  // "occlud": independent of the scene's
  std::uniform_real_distribution<double> u(0.0, 1.0);
  side_ = u(rng) < 0.5 ? -1.0 : 1.0;
  if (!enabled) return;
  double t = 1.0 + u(rng);  // the first frames stay clear: the peers initialise on frame 0
  while (t < duration_s) {
    OcclusionEpisode e;
    e.t_start_s = t;
    e.dwell_s = 0.3 + 0.7 * u(rng);
    e.target = static_cast<std::size_t>(std::min(2.0, std::floor(3.0 * u(rng))));
    e.depth_m = 0.015 + 0.015 * u(rng);
    episodes_.push_back(e);
    t += 2.0 + u(rng);
  }
}

Vector3 OcclusionScript::wrist_E(double t_s, const std::array<Vector3, kMarkerCount>& p_E_markers,
                                 const Vector3& up_E, const Vector3& p_E_rcm) const {
  const Vector3 centre = (p_E_markers[0] + p_E_markers[1] + p_E_markers[2]) / 3.0;
  const Vector3 view = centre.normalized();
  const Vector3 e_lat = view.cross(up_E).normalized();
  const Vector3 e_up = e_lat.cross(view);
  // (lateral, up, depth in front of the needle) of the tool's axis point.
  Vector3 park(side_ * kParkLateral_m, kParkUp_m, kParkDepth_m);
  Vector3 at = park;
  for (const OcclusionEpisode& e : episodes_) {
    if (t_s < e.t_start_s || t_s >= e.end_s()) continue;
    // The point on the target marker's line of sight at the episode's depth.
    const Vector3& p = p_E_markers[e.target];
    const Vector3 on_ray = p - e.depth_m * p.normalized();
    const Vector3 base = centre - e.depth_m * view;
    const double x = (on_ray - base).dot(e_lat);
    const double h = (on_ray - base).dot(e_up);
    const Vector3 in(x + side_ * kDriftHalf_m, h, e.depth_m);
    const Vector3 out(x - side_ * kDriftHalf_m, h, e.depth_m);
    const double tau = t_s - e.t_start_s;
    if (tau < kMove_s) {
      at = park + sim_world::min_jerk(tau / kMove_s) * (in - park);
    } else if (tau < kMove_s + e.dwell_s) {
      at = in + ((tau - kMove_s) / e.dwell_s) * (out - in);
    } else {
      at = out + sim_world::min_jerk((tau - kMove_s - e.dwell_s) / kMove_s) * (park - out);
    }
    break;
  }
  const Vector3 axis_point = centre - at.z() * view + at.x() * e_lat + at.y() * e_up;
  return axis_point + kShaftBeyond_m * (axis_point - p_E_rcm).normalized();
}

nlohmann::json OcclusionScript::schedule_json(double t_s) const {
  nlohmann::json list = nlohmann::json::array();
  for (const OcclusionEpisode& e : episodes_) {
    if (e.t_start_s >= t_s) continue;
    list.push_back({{"start_s", e.t_start_s},
                    {"dwell_s", e.dwell_s},
                    {"target", marker_name(kAllMarkers[e.target])},
                    {"depth_mm", e.depth_m * 1e3}});
  }
  return list;
}

bool instrument_joints(const PsmModel& model, const Vector3& p_R_wrist, JointPositions& q) {
  q = JointPositions();
  for (const ArmSolution& arm : model.arm_solutions(p_R_wrist)) {
    if (arm.branch != "B") continue;
    q[0] = arm.outer_yaw_rad;
    q[1] = arm.outer_pitch_rad;
    q[2] = arm.insertion_m;
  }
  if (model.check_limits(q).is_ok()) return true;
  q = model.clamp_to_limits(q);
  return false;
}

/// One line of --frames-out: for each marker (tip, middle, tail) whether it is hidden, its

}  // namespace needlepick::bench
