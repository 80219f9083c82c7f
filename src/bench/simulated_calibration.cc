#include "bench/simulated_calibration.h"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <stdexcept>
#include <string>

#include "app/data_paths.h"
#include "bench/default_path.h"
#include "calibration/absolute_orientation.h"
#include "calibration/stereo_calibration.h"
#include "calibration/transform_file.h"
#include "calibration/workspace_calibration.h"
#include "core/time.h"
#include "firmware_sim/arm/arm_config.h"
#include "firmware_sim/arm/psm_arm.h"
#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene_config.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "firmware_sim/world/workspace.h"
#include "kinematics/psm_model.h"
#include "robot_io/robot_io_config.h"
#include "vision/stereo_rig.h"

namespace needlepick::bench {
namespace {

constexpr double kRadToDeg = 180.0 / std::numbers::pi;
constexpr double kMmPerM = 1e3;
/// Where the workspace board's centre is laid on the floor (below the nominal needle). Unit: m.
const Vector3 kWorkspaceBoardCentre_W(0.03, 0.03, 0.0);

Eigen::Matrix3d to_eigen(const cv::Matx33d& m) {
  Eigen::Matrix3d e;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) e(r, c) = m(r, c);
  }
  return e;
}

nlohmann::json pose_error(const Pose& X_estimated, const Pose& X_true) {
  return {
      {"position_error_mm", (X_estimated.translation() - X_true.translation()).norm() * kMmPerM},
      {"angle_error_deg",
       rotation_angle_between(X_estimated.linear(), X_true.linear()) * kRadToDeg}};
}

// ---------------------------------------------------------------------------------------------
// (a) Stereo calibration on rendered 3 mm boards.

/// A board pose 60-100 mm in front of the camera, tilted up to 35 degrees, turned in its plane
/// by at most 15 degrees (more would let OpenCV number the corners from the other end in one
/// eye and not the other), with its centre within the central part of the view.
Pose random_board_pose(std::mt19937_64& rng, const sim_world::ChessboardSpec& board) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double depth = 0.060 + 0.040 * unit(rng);
  const Vector3 p_E_centre((unit(rng) - 0.5) * 0.35 * depth, (unit(rng) - 0.5) * 0.25 * depth,
                           depth);
  const double tilt_axis = 2.0 * std::numbers::pi * unit(rng);
  const double tilt = (35.0 / kRadToDeg) * std::sqrt(unit(rng));
  const double spin = (unit(rng) - 0.5) * (30.0 / kRadToDeg);
  const Rotation R_EB =
      Eigen::AngleAxisd(tilt, Vector3(std::cos(tilt_axis), std::sin(tilt_axis), 0.0)).matrix() *
      Eigen::AngleAxisd(spin, Vector3::UnitZ()).matrix();
  const Vector3 p_B_centre(0.5 * (board.cols - 1) * board.square_m,
                           0.5 * (board.rows - 1) * board.square_m, 0.0);
  Pose X_EB = Pose::Identity();
  X_EB.linear() = R_EB;
  X_EB.translation() = p_E_centre - R_EB * p_B_centre;
  return X_EB;
}

struct StereoStage {
  StereoCalibration calibration;
  nlohmann::json report;
};

StereoStage run_stereo_stage(sim_world::StereoRenderer& renderer, const StereoRig& rig_true,
                             const SimulatedCalibrationOptions& options, std::mt19937_64& rng) {
  const std::filesystem::path dir = options.out_dir / "stereo";
  std::filesystem::create_directories(dir);
  sim_world::ChessboardSpec board;  // 9x6 inner corners, 3 mm: the paper's stereo board
  std::vector<StereoImagePair> pairs;
  cv::Mat left, right;
  sim_world::ChessboardTruth truth;
  int attempts = 0;
  while (static_cast<int>(pairs.size()) < options.stereo_views) {
    if (++attempts > 50 * options.stereo_views) {
      throw std::runtime_error("calibrate simulate: could not place the stereo boards in view");
    }
    const Pose X_EB = random_board_pose(rng, board);
    renderer.render_chessboard(board, X_EB, attempts, left, right, truth);
    if (!truth.all_corners_in_image[0] || !truth.all_corners_in_image[1]) continue;
    char name[32];
    std::snprintf(name, sizeof(name), "%02zu.png", pairs.size());
    const StereoImagePair pair{dir / (std::string("left_") + name),
                               dir / (std::string("right_") + name)};
    cv::imwrite(pair.left.string(), left);
    cv::imwrite(pair.right.string(), right);
    pairs.push_back(pair);
  }
  const ChessboardSpec spec{board.cols, board.rows, board.square_m};
  Result<StereoCalibration> c = calibrate_stereo(pairs, spec);
  if (!c) throw std::runtime_error("calibrate simulate: stereo: " + c.status().message());
  const StereoCalibration& s = *c;
  const cv::Matx33d K1(s.K1), K2(s.K2);
  const auto focal_error_percent = [](const cv::Matx33d& K, const cv::Matx33d& K_true) {
    return std::max(std::abs(K(0, 0) / K_true(0, 0) - 1.0),
                    std::abs(K(1, 1) / K_true(1, 1) - 1.0)) *
           100.0;
  };
  const auto principal_error_px = [](const cv::Matx33d& K, const cv::Matx33d& K_true) {
    return std::hypot(K(0, 2) - K_true(0, 2), K(1, 2) - K_true(1, 2));
  };
  const cv::Matx33d R_FE(s.R);
  StereoStage stage{s, {}};
  stage.report = {{"views", options.stereo_views},
                  {"pairs_used", s.pairs_used},
                  {"rms_px", s.rms_px},
                  {"rms_left_px", s.rms_left_px},
                  {"rms_right_px", s.rms_right_px},
                  {"focal_error_percent",
                   {{"left", focal_error_percent(K1, rig_true.K1())},
                    {"right", focal_error_percent(K2, rig_true.K2())}}},
                  {"principal_point_error_px",
                   {{"left", principal_error_px(K1, rig_true.K1())},
                    {"right", principal_error_px(K2, rig_true.K2())}}},
                  {"baseline_mm", s.baseline_m() * kMmPerM},
                  {"baseline_true_mm", rig_true.baseline_m() * kMmPerM},
                  {"baseline_error_mm", std::abs(s.baseline_m() - rig_true.baseline_m()) * kMmPerM},
                  {"rotation_error_deg",
                   rotation_angle_between(to_eigen(R_FE), to_eigen(rig_true.R_FE())) * kRadToDeg},
                  {"paper", "Zhang's method on a 3 mm chessboard; no stereo figure reported"}};
  return stage;
}

// ---------------------------------------------------------------------------------------------
// (c), (d) The arm touching and sweeping the boards.

/// Drives the simulated PSM in lock step on a simulated clock, as an operator would: moves the
/// tool tip to a goal with the tool pointing down (-z_W), looks at where the tip really is and
/// corrects, then reads what the robot reports (nominal FK of the measured joints).
class ArmOperator {
 public:
  ArmOperator(const sim_arm::FirmwareSimConfig& config, const Pose& X_RW_true, std::uint64_t seed)
      : arm_(config.arm, config.judge, PsmModel(sim_arm::load_arm_kinematics(config.arm)), seed),
        X_RW_(X_RW_true) {
    // The tool points down the workspace's z axis (x_K along x_W): a rotation of pi about x_W.
    R_RK_ = X_RW_.linear() * Eigen::AngleAxisd(std::numbers::pi, Vector3::UnitX()).matrix();
    if (!arm_.state_command(StateCommand::kEnable)) fail("enable refused");
    run_for(0.6);
    if (!arm_.state_command(StateCommand::kHome)) fail("home refused");
    for (int k = 0; k < 100 && !arm_.is_homed(); ++k) run_for(0.05);
    if (!arm_.is_homed()) fail("did not home");
  }

  /// Puts the TRUE tip within 10 micrometres of p_R_goal (up to four corrections). False when
  /// the goal is out of reach.
  bool place_tip(const Vector3& p_R_goal) {
    Vector3 p_R_command = p_R_goal;
    for (int k = 0; k < 4; ++k) {
      Pose X_RT = Pose::Identity();
      X_RT.linear() = R_RK_;
      X_RT.translation() = p_R_command;
      // T is jaw_tip_offset along z_K from K, with K's orientation.
      const Pose X_RK = X_RT * Eigen::Translation3d(0.0, 0.0, -jaw_tip_offset());
      const Result<IkSolution> ik = arm_.model().inverse(X_RK, arm_.measured_js().position);
      if (!ik || ik->position_error_m > 1e-5) return false;
      if (!arm_.move_jp(ik->joints)) return false;
      for (int t = 0; t < 200 && (t == 0 || arm_.is_busy()); ++t) run_for(0.01);
      run_for(0.05);  // settle onto the friction-limited steady state
      if (arm_.phase() != sim_arm::ArmPhase::kEnabled) fail(arm_.fault_reason());
      const Vector3 error = p_R_goal - arm_.true_tool_tip().translation();
      if (error.norm() < 1e-5) return true;
      p_R_command += error;
    }
    return true;
  }

  /// What the user gets: nominal FK of the measured joints.
  Vector3 measured_tip_R() const {
    return arm_.model().forward_tool_tip(arm_.measured_js().position).translation();
  }
  Vector3 true_tip_R() const { return arm_.true_tool_tip().translation(); }
  const sim_arm::SimulatedPsm& arm() const { return arm_; }

 private:
  double jaw_tip_offset() const { return arm_.model().config().jaw_tip_offset_m; }
  void run_for(double seconds) {
    const Timestamp end = arm_.now() + from_seconds(seconds);
    // 5 ms steps with a keep-alive each: well inside the 30 ms watchdog.
    while (arm_.now() < end) {
      arm_.step_to(std::min(end, arm_.now() + from_seconds(0.005)));
      arm_.keep_alive();
    }
  }
  [[noreturn]] static void fail(const std::string& what) {
    throw std::runtime_error("calibrate simulate: arm: " + what);
  }

  sim_arm::SimulatedPsm arm_;
  Pose X_RW_;
  Rotation R_RK_;
};

/// Inner corners spread over the boards, alternating between them, away from the edges.
std::vector<Vector3> touch_candidates_W(const sim_world::Workspace& workspace) {
  // Fractions of each board's extent; the list is longer than needed so that unreachable
  // corners can be skipped.
  const std::vector<std::pair<double, double>> fractions{
      {0.3, 0.3}, {0.7, 0.3}, {0.3, 0.7}, {0.7, 0.7}, {0.5, 0.5},
      {0.2, 0.5}, {0.5, 0.2}, {0.8, 0.5}, {0.5, 0.8}, {0.4, 0.6}};
  std::vector<Vector3> corners;
  for (const auto& [fu, fv] : fractions) {
    for (const sim_world::WorkspacePlane& plane : workspace.planes_W()) {
      const int i = std::clamp(static_cast<int>(std::lround(fu * plane.squares_x())), 1,
                               plane.squares_x() - 1);
      const int j = std::clamp(static_cast<int>(std::lround(fv * plane.squares_y())), 1,
                               plane.squares_y() - 1);
      corners.push_back(plane.inner_corner(i, j));
    }
  }
  return corners;
}

}  // namespace

double mean_distance_to_fitted_plane(const std::vector<Eigen::Vector3d>& points) {
  if (points.size() < 3) throw std::invalid_argument("plane fit needs at least 3 points");
  Vector3 centroid = Vector3::Zero();
  for (const Vector3& p : points) centroid += p;
  centroid /= static_cast<double>(points.size());
  Eigen::MatrixXd centred(points.size(), 3);
  for (std::size_t k = 0; k < points.size(); ++k) {
    centred.row(static_cast<Eigen::Index>(k)) = (points[k] - centroid).transpose();
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(centred, Eigen::ComputeThinV);
  const Vector3 n = svd.matrixV().col(2);
  // The paper's D_mean: the mean of (n; d)^T p_i / |n| over the m scanned points, taken in
  // absolute value so that points on either side do not cancel.
  double sum = 0.0;
  for (const Vector3& p : points) sum += std::abs(n.dot(p - centroid));
  return sum / static_cast<double>(points.size());
}

nlohmann::json run_simulated_calibration(const SimulatedCalibrationOptions& options) {
  if (options.out_dir.empty()) throw std::invalid_argument("calibrate simulate: no output dir");
  if (options.stereo_views < 3 || options.touch_corners < 3 || options.scan_points < 9) {
    throw std::invalid_argument(
        "calibrate simulate: need at least 3 stereo views, 3 corners and 9 scan points");
  }
  std::filesystem::create_directories(options.out_dir);
  std::mt19937_64 rng(options.seed);

  const std::filesystem::path& config_dir = app::data_paths().config;
  const StereoRig rig_true = StereoRig::load(or_default(
      options.camera_calibration, sim_world::default_camera_calibration_path(config_dir)));
  const sim_world::SceneConfig scene = sim_world::load_scene_config(
      or_default(options.scene_config, sim_world::default_scene_config_path(config_dir)));
  const sim_world::SyntheticSourceConfig source = sim_world::load_synthetic_source_config(
      or_default(options.renderer_config, sim_world::default_renderer_config_path(config_dir)),
      config_dir);
  sim_world::StereoRenderer renderer(scene, rig_true, source.renderer,
                                     options.seed * 0x9e3779b97f4a7c15ULL + 5);

  // (a) Stereo calibration.
  const StereoStage stereo = run_stereo_stage(renderer, rig_true, options, rng);
  const std::filesystem::path stereo_file = options.out_dir / "stereo.yaml";
  save_stereo_calibration(stereo_file, stereo.calibration,
                          {9, 6, sim_world::ChessboardSpec{}.square_m});
  // Everything downstream uses the estimated calibration, read back as the pipeline will.
  const StereoRig rig_estimated = StereoRig::load(stereo_file, rig_true.image_size());

  // (b) X_EW: a 10 mm board of 5x4 inner corners (the paper checks X_EW on 20 corners;
  // cols + rows odd so its origin is unambiguous) laid on the floor at a known place in W, axes
  // along W's, centred under the needle's nominal position where the camera sees it well lit.
  const sim_world::ChessboardSpec workspace_board{5, 4, scene.workspace.square_size_m};
  Pose X_WB = Pose::Identity();
  X_WB.translation() = kWorkspaceBoardCentre_W -
                       Vector3(0.5 * (workspace_board.cols - 1) * workspace_board.square_m,
                               0.5 * (workspace_board.rows - 1) * workspace_board.square_m, 0.0);
  const Pose X_EW_true = scene.camera.X_WE.inverse();
  cv::Mat left, right;
  sim_world::ChessboardTruth board_truth;
  renderer.render_chessboard(workspace_board, X_EW_true * X_WB, 100000, left, right, board_truth);
  if (!board_truth.all_corners_in_image[0] || !board_truth.all_corners_in_image[1]) {
    throw std::runtime_error("calibrate simulate: the workspace board is not fully in view");
  }
  const std::filesystem::path workspace_dir = options.out_dir / "workspace";
  std::filesystem::create_directories(workspace_dir);
  cv::imwrite((workspace_dir / "left.png").string(), left);
  cv::imwrite((workspace_dir / "right.png").string(), right);
  const ChessboardSpec board_spec{workspace_board.cols, workspace_board.rows,
                                  workspace_board.square_m};
  const Result<WorkspaceCalibration> ws_board =
      calibrate_workspace(left, right, rig_estimated, board_spec);
  if (!ws_board) {
    throw std::runtime_error("calibrate simulate: workspace: " + ws_board.status().message());
  }
  // The board's frame B is W up to the known placement: X_EW = X_EB X_BW.
  WorkspaceCalibration ws = *ws_board;
  ws.X_EW = ws_board->X_EW * X_WB.inverse();
  double true_map_error_sum = 0.0, true_map_error_max = 0.0;
  for (int j = 0; j < board_spec.rows; ++j) {
    for (int i = 0; i < board_spec.cols; ++i) {
      const Vector3 p_W = X_WB * board_corner_W(board_spec, i, j);
      const double e = (ws.X_EW * p_W - X_EW_true * p_W).norm();
      true_map_error_sum += e;
      true_map_error_max = std::max(true_map_error_max, e);
    }
  }
  const int board_corners = board_spec.rows * board_spec.cols;
  const std::filesystem::path X_EW_file = options.out_dir / "X_EW.yaml";
  save_transform(X_EW_file, "X_EW", ws.X_EW,
                 {{"reprojection_rms_px", ws.reprojection_rms_px},
                  {"corner_error_mean_m", ws.corner_error_mean_m},
                  {"corner_error_max_m", ws.corner_error_max_m}});
  nlohmann::json X_EW_report = pose_error(ws.X_EW.inverse(), X_EW_true.inverse());
  X_EW_report["note"] = "errors of X_WE (camera position in W)";
  X_EW_report["reprojection_rms_px"] = ws.reprojection_rms_px;
  X_EW_report["corner_error_mm"] = {{"mean", ws.corner_error_mean_m * kMmPerM},
                                    {"max", ws.corner_error_max_m * kMmPerM},
                                    {"count", ws.corner_count}};
  X_EW_report["corner_error_vs_truth_mm"] = {{"mean", true_map_error_sum / board_corners * kMmPerM},
                                             {"max", true_map_error_max * kMmPerM},
                                             {"count", board_corners}};
  X_EW_report["paper_mm"] = 0.88;

  // (c) X_RW from the tool tip on board corners.
  sim_arm::FirmwareSimConfig arm_config = sim_arm::load_firmware_sim_config(
      or_default(options.firmware_sim_config, default_firmware_sim_config_path(config_dir)),
      config_dir);
  // The arm of the configuration, with its one systematic error (drawn from its arm_seed): the
  // same arm the trials run, as a user registers X_RW with the arm they then use. The seed
  // below only draws this session's sensor noise.
  // The tip is meant to touch the boards here; the judge's board planes would count every
  // contact as a violation.
  arm_config.judge.workspace_planes.clear();
  ArmOperator arm(arm_config, scene.X_RW, options.seed * 0x2545f4914f6cdd1dULL + 7);
  const sim_world::Workspace workspace(scene.workspace);
  std::normal_distribution<double> placement(0.0, options.tip_placement_noise_m);
  std::vector<PointPair> pairs;
  double kinematic_error_sum = 0.0;
  int skipped = 0;
  for (const Vector3& p_W_corner : touch_candidates_W(workspace)) {
    if (static_cast<int>(pairs.size()) == options.touch_corners) break;
    const Vector3 noise(placement(rng), placement(rng), placement(rng));
    if (!arm.place_tip(scene.X_RW * p_W_corner + noise)) {
      ++skipped;
      continue;
    }
    kinematic_error_sum += (arm.measured_tip_R() - arm.true_tip_R()).norm();
    pairs.push_back({arm.measured_tip_R(), p_W_corner});
  }
  if (static_cast<int>(pairs.size()) < options.touch_corners) {
    throw std::runtime_error("calibrate simulate: only " + std::to_string(pairs.size()) +
                             " board corners reachable");
  }
  const Result<RegistrationResult> reg = register_points(pairs);
  if (!reg) throw std::runtime_error("calibrate simulate: register: " + reg.status().message());
  const Pose& X_RW_estimated = reg->X_AB;
  const std::filesystem::path X_RW_file = options.out_dir / "X_RW.yaml";
  save_transform(X_RW_file, "X_RW", X_RW_estimated,
                 {{"rms_m", reg->rms_m},
                  {"max_m", reg->max_m},
                  {"inliers", static_cast<double>(reg->inliers.size())},
                  {"pairs", static_cast<double>(pairs.size())}});
  nlohmann::json X_RW_report = pose_error(X_RW_estimated, scene.X_RW);
  X_RW_report["corners"] = pairs.size();
  X_RW_report["unreachable_skipped"] = skipped;
  X_RW_report["inliers"] = reg->inliers.size();
  X_RW_report["residual_rms_mm"] = reg->rms_m * kMmPerM;
  X_RW_report["residual_max_mm"] = reg->max_m * kMmPerM;
  // The error where it matters: at the touched corners, not at W's origin (the corner where the
  // boards meet), to which the translation error above extrapolates.
  double map_error_sum = 0.0;
  for (const PointPair& pair : pairs) {
    map_error_sum += (X_RW_estimated * pair.p_B - scene.X_RW * pair.p_B).norm();
  }
  X_RW_report["corner_map_error_mean_mm"] =
      map_error_sum / static_cast<double>(pairs.size()) * kMmPerM;
  X_RW_report["kinematic_error_mean_mm"] =
      kinematic_error_sum / static_cast<double>(pairs.size()) * kMmPerM;
  X_RW_report["paper_mm"] = 1.0;

  // (d) Plane scan: the tip swept over each board in a raster, the measured tips mapped to W
  // through the estimated X_RW, a plane fitted per board (paper's D_mean).
  const Pose X_WR_estimated = X_RW_estimated.inverse();
  std::normal_distribution<double> contact(0.0, options.scan_contact_noise_m);
  const int boards = static_cast<int>(workspace.planes_W().size());
  const int per_board = options.scan_points / boards;
  const int side = std::max(3, static_cast<int>(std::ceil(std::sqrt(per_board))));
  nlohmann::json per_plane = nlohmann::json::object();
  double distance_sum = 0.0, true_plane_sum = 0.0;
  int scanned = 0, scan_skipped = 0;
  for (const sim_world::WorkspacePlane& plane : workspace.planes_W()) {
    std::vector<Vector3> cloud_W;
    double true_plane_board = 0.0;
    for (int k = 0; k < side * side && static_cast<int>(cloud_W.size()) < per_board; ++k) {
      const int row = k / side;
      const int col = row % 2 == 0 ? k % side : side - 1 - k % side;  // boustrophedon sweep
      // The central 60 % of the board: the sweep keeps clear of the edges where boards meet.
      const double u = (0.2 + 0.6 * col / (side - 1)) * plane.width_m;
      const double v = (0.2 + 0.6 * row / (side - 1)) * plane.height_m;
      const Vector3 p_W = plane.X_AB * Vector3(u, v, contact(rng));
      if (!arm.place_tip(scene.X_RW * p_W)) {
        ++scan_skipped;
        continue;
      }
      const Vector3 p_W_measured = X_WR_estimated * arm.measured_tip_R();
      cloud_W.push_back(p_W_measured);
      true_plane_board += std::abs(plane.normal().dot(p_W_measured - plane.point()));
    }
    if (cloud_W.size() < 3) {
      throw std::runtime_error("calibrate simulate: plane scan: board " + plane.name +
                               " unreachable");
    }
    const double d_mean = mean_distance_to_fitted_plane(cloud_W);
    per_plane[plane.name] = {{"points", cloud_W.size()},
                             {"mean_mm", d_mean * kMmPerM},
                             {"mean_to_true_plane_mm",
                              true_plane_board / static_cast<double>(cloud_W.size()) * kMmPerM}};
    distance_sum += d_mean * static_cast<double>(cloud_W.size());
    true_plane_sum += true_plane_board;
    scanned += static_cast<int>(cloud_W.size());
  }
  const nlohmann::json plane_scan = {{"points", scanned},
                                     {"unreachable_skipped", scan_skipped},
                                     {"mean_mm", distance_sum / scanned * kMmPerM},
                                     {"mean_to_true_planes_mm", true_plane_sum / scanned * kMmPerM},
                                     {"planes", per_plane},
                                     {"paper_mm", 0.94}};

  return {{"seed", options.seed},
          {"stereo", stereo.report},
          {"X_EW", X_EW_report},
          {"X_RW", X_RW_report},
          {"plane_scan", plane_scan},
          {"files",
           {{"stereo", stereo_file.string()},
            {"X_EW", X_EW_file.string()},
            {"X_RW", X_RW_file.string()},
            {"stereo_images", (options.out_dir / "stereo").string()},
            {"workspace_images", workspace_dir.string()}}}};
}

}  // namespace needlepick::bench
