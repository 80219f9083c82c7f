#include "firmware_sim/arm/arm_accuracy.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "calibration/absolute_orientation.h"
#include "firmware_sim/arm/psm_arm.h"
#include "kinematics/psm_model.h"

namespace needlepick::sim_arm {
namespace {

constexpr double kMmPerM = 1000.0;
constexpr double kDeg = std::numbers::pi / 180.0;
// How far past the goal each approach starts, per joint: well beyond every backlash width, so
// that the slack is fully taken up on the approach side. rad (m for the insertion).
const Vector6 kApproachStep{0.05, 0.05, 0.01, 0.2, 0.2, 0.2};
// The grid covers the needle's waypoint box grown by this much on every side (a needle of the
// shipped 26 mm half circle reaches 8.3 mm from its centre). m.
constexpr double kWorkspaceMargin_m = 0.01;
// The tool never goes lower than this above the floor of W. m.
constexpr double kFloorClearance_m = 0.005;
// Orientations of the grid: the tool points down -z_W, tilted by up to this about x_W and y_W
// and rolled about its shaft by up to kMaxRoll; the jaw opens up to kMaxJaw. rad.
constexpr double kMaxTilt = 20.0 * kDeg;
constexpr double kMaxRoll = 60.0 * kDeg;
constexpr double kMaxJaw = 0.8;
// Largest jaw step per servo goal: below the jaw's 0.6 rad tracking tolerance. rad.
constexpr double kJawStep = 0.3;

/// Element `index` (from 1) of the van der Corput sequence in `base`: the Halton coordinates
/// that spread the grid evenly through the workspace for any number of poses.
double halton(int index, int base) {
  double f = 1.0;
  double r = 0.0;
  for (int i = index; i > 0; i /= base) {
    f /= base;
    r += f * (i % base);
  }
  return r;
}

nlohmann::json stats_mm(std::vector<double> values_m) {
  if (values_m.empty()) return nullptr;
  std::sort(values_m.begin(), values_m.end());
  double sum = 0.0;
  for (double v : values_m) sum += v;
  const auto at = [&](double q) {
    // Linear interpolation between order statistics.
    const double pos = q * static_cast<double>(values_m.size() - 1);
    const auto lo = static_cast<std::size_t>(std::floor(pos));
    const std::size_t hi = std::min(lo + 1, values_m.size() - 1);
    return values_m[lo] + (pos - static_cast<double>(lo)) * (values_m[hi] - values_m[lo]);
  };
  return {{"mean", sum / static_cast<double>(values_m.size()) * kMmPerM},
          {"median", at(0.5) * kMmPerM},
          {"p95", at(0.95) * kMmPerM},
          {"max", values_m.back() * kMmPerM},
          {"count", values_m.size()}};
}

/// Drives the arm through its PID and state machine as a PC would: 5 ms steps, each with a
/// keep-alive.
class ArmDriver {
 public:
  ArmDriver(const FirmwareSimConfig& config, std::uint64_t seed)
      : arm_(config.arm, judge_without_planes(config.judge),
             PsmModel(load_arm_kinematics(config.arm)), seed) {
    require(arm_.state_command(StateCommand::kEnable), "enable");
    run_for(config.arm.power_on_time_s + 0.2);
    require(arm_.state_command(StateCommand::kHome), "home");
    for (int k = 0; k < 200 && !arm_.is_homed(); ++k) run_for(0.05);
    if (!arm_.is_homed()) throw std::runtime_error("arm accuracy: the arm did not home");
  }

  void move_and_settle(const JointPositions& goal) {
    require(arm_.move_jp(goal), "move_jp");
    for (int k = 0; k < 400 && (k == 0 || arm_.is_busy()); ++k) run_for(0.01);
    run_for(0.2);  // settle onto the friction-limited steady state
    check_enabled();
  }

  void jaw_to(double goal_rad) {
    double jaw = arm_.jaw_setpoint_js().position_rad;
    while (std::abs(goal_rad - jaw) > 1e-12) {
      jaw += std::clamp(goal_rad - jaw, -kJawStep, kJawStep);
      require(arm_.jaw_servo_jp(jaw), "jaw/servo_jp");
      run_for(0.15);
    }
    check_enabled();
  }

  void run_for(double seconds) {
    const Timestamp end = arm_.now() + from_seconds(seconds);
    while (arm_.now() < end) {
      arm_.step_to(std::min(end, arm_.now() + from_seconds(0.005)));
      arm_.keep_alive();
    }
  }

  const SimulatedPsm& arm() const { return arm_; }

 private:
  static JudgeConfig judge_without_planes(JudgeConfig judge) {
    judge.workspace_planes.clear();
    return judge;
  }
  void require(const Status& s, const char* what) const {
    if (!s) throw std::runtime_error(std::string("arm accuracy: ") + what + ": " + s.message());
  }
  void check_enabled() const {
    if (arm_.phase() != ArmPhase::kEnabled) {
      throw std::runtime_error("arm accuracy: the arm faulted: " + arm_.fault_reason());
    }
  }

  SimulatedPsm arm_;
};

}  // namespace

nlohmann::json arm_error_to_json(const ArmErrorConfig& e) {
  return {{"arm_seed", e.arm_seed},
          {"joint_offsets",
           {{"enabled", e.joint_offsets.enabled},
            {"std", e.joint_offsets.std_dev},
            {"insertion_scale_std", e.joint_offsets.insertion_scale_std}}},
          {"backlash", {{"enabled", e.backlash.enabled}, {"width", e.backlash.width}}},
          {"cable_stretch",
           {{"enabled", e.cable_stretch.enabled},
            {"compliance", e.cable_stretch.compliance},
            {"gravity_load", e.cable_stretch.gravity_load},
            {"gravity_R", e.cable_stretch.gravity_R}}},
          {"jaw_coupling",
           {{"enabled", e.jaw_coupling.enabled},
            {"wrist_pitch_std", e.jaw_coupling.wrist_pitch_std},
            {"wrist_yaw_std", e.jaw_coupling.wrist_yaw_std}}}};
}

nlohmann::json measure_arm_accuracy(const FirmwareSimConfig& config,
                                    const sim_world::SceneConfig& scene,
                                    const ArmAccuracyOptions& options) {
  if (options.poses < 3) throw std::invalid_argument("arm accuracy: needs at least 3 poses");
  ArmDriver driver(config, options.seed);
  const SimulatedPsm& arm = driver.arm();
  const PsmModel& model = arm.model();
  const double jaw_tip_offset_m = model.config().jaw_tip_offset_m;

  const sim_world::WaypointConfig& box = scene.assistant.waypoints;
  const Vector3 lo_W(box.box_min_W.x() - kWorkspaceMargin_m, box.box_min_W.y() - kWorkspaceMargin_m,
                     std::max(kFloorClearance_m, box.box_min_W.z() - kWorkspaceMargin_m));
  const Vector3 hi_W = box.box_max_W + Vector3::Constant(kWorkspaceMargin_m);

  std::vector<PointPair> pairs;      // p_A: true tip, p_B: reported tip, both in R
  std::vector<double> before_m;      // |true − reported| per approach
  std::vector<double> loop_width_m;  // |true tip from above − from below| per pose
  int unreachable = 0;
  for (int k = 1; k <= options.poses; ++k) {
    const Vector3 p_W(lo_W.x() + halton(k, 2) * (hi_W.x() - lo_W.x()),
                      lo_W.y() + halton(k, 3) * (hi_W.y() - lo_W.y()),
                      lo_W.z() + halton(k, 5) * (hi_W.z() - lo_W.z()));
    const double tilt_x = (2.0 * halton(k, 7) - 1.0) * kMaxTilt;
    const double tilt_y = (2.0 * halton(k, 11) - 1.0) * kMaxTilt;
    const double roll = (2.0 * halton(k, 13) - 1.0) * kMaxRoll;
    const double jaw = halton(k, 17) * kMaxJaw;
    // The tool points down -z_W (a half turn about x_W), then tilts and rolls about its shaft.
    const Rotation R_WT =
        (Eigen::AngleAxisd(tilt_x, Vector3::UnitX()) * Eigen::AngleAxisd(tilt_y, Vector3::UnitY()) *
         Eigen::AngleAxisd(std::numbers::pi, Vector3::UnitX()) *
         Eigen::AngleAxisd(roll, Vector3::UnitZ()))
            .toRotationMatrix();
    Pose X_RT = Pose::Identity();
    X_RT.linear() = scene.X_RW.linear() * R_WT;
    X_RT.translation() = scene.X_RW * p_W;
    const Pose X_RK = X_RT * Eigen::Translation3d(0.0, 0.0, -jaw_tip_offset_m);
    const Result<IkSolution> ik = model.inverse(X_RK, arm.setpoint_js().position);
    if (!ik || ik->position_error_m > 1e-6 || !model.check_limits(ik->joints)) {
      ++unreachable;
      continue;
    }
    driver.jaw_to(jaw);
    Vector3 true_tip_from[2];
    for (int side = 0; side < 2; ++side) {
      const double sign = side == 0 ? -1.0 : 1.0;
      const JointPositions start = model.clamp_to_limits(
          JointPositions(Vector6(ik->joints.vector() + sign * kApproachStep)));
      driver.move_and_settle(start);
      driver.move_and_settle(ik->joints);
      const Vector3 reported = model.forward_tool_tip(arm.measured_js().position).translation();
      const Vector3 truth = arm.true_tool_tip().translation();
      pairs.push_back({truth, reported});
      before_m.push_back((truth - reported).norm());
      true_tip_from[side] = truth;
    }
    loop_width_m.push_back((true_tip_from[1] - true_tip_from[0]).norm());
  }
  if (loop_width_m.size() < 3) {
    throw std::runtime_error("arm accuracy: only " + std::to_string(loop_width_m.size()) +
                             " poses reachable");
  }

  // Every point counts (no outlier is expected from the arm itself): the inlier threshold is
  // far above any error the model can make.
  RobustRegistrationOptions reg_options;
  reg_options.inlier_threshold_m = 0.05;
  const Result<RegistrationResult> reg = register_points(pairs, reg_options);
  if (!reg) throw std::runtime_error("arm accuracy: registration: " + reg.status().message());
  std::vector<double> after_m;
  Vector3 bias = Vector3::Zero();
  Vector3 sum_sq = Vector3::Zero();
  for (const PointPair& p : pairs) {
    const Vector3 e = p.p_A - reg->X_AB * p.p_B;
    after_m.push_back(e.norm());
    bias += e;
    sum_sq += e.cwiseProduct(e);
  }
  const double n = static_cast<double>(pairs.size());
  bias /= n;
  const Vector3 rms = (sum_sq / n).cwiseSqrt();
  const Eigen::AngleAxisd correction(reg->X_AB.linear());

  return {{"tip_error_mm", stats_mm(after_m)},
          {"before_registration_mm", stats_mm(before_m)},
          {"bias_mm",
           {{"x", bias.x() * kMmPerM}, {"y", bias.y() * kMmPerM}, {"z", bias.z() * kMmPerM}}},
          {"rms_per_axis_mm",
           {{"x", rms.x() * kMmPerM}, {"y", rms.y() * kMmPerM}, {"z", rms.z() * kMmPerM}}},
          {"hysteresis_loop_width_mm", stats_mm(loop_width_m)},
          {"registration",
           {{"note", "X maps the reported (nominal FK) tips onto the true tips, frame R"},
            {"rotation_deg", correction.angle() / kDeg},
            {"translation_mm", reg->X_AB.translation().norm() * kMmPerM},
            {"rms_mm", reg->rms_m * kMmPerM},
            {"inliers", reg->inliers.size()}}},
          {"poses",
           {{"requested", options.poses},
            {"measured", loop_width_m.size()},
            {"unreachable_skipped", unreachable},
            {"points", pairs.size()}}},
          {"config",
           {{"seed", options.seed},
            {"workspace_W_m",
             {{"min", {lo_W.x(), lo_W.y(), lo_W.z()}}, {"max", {hi_W.x(), hi_W.y(), hi_W.z()}}}},
            {"approach_step",
             {kApproachStep[0], kApproachStep[1], kApproachStep[2], kApproachStep[3],
              kApproachStep[4], kApproachStep[5]}},
            {"arm_error", arm_error_to_json(config.arm.error)}}}};
}

}  // namespace needlepick::sim_arm
