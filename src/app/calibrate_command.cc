#include "app/calibrate_command.h"

#include "bench/simulated_calibration.h"
#include "calibration/absolute_orientation.h"
#include "calibration/stereo_calibration.h"
#include "calibration/transform_file.h"
#include "calibration/workspace_calibration.h"
#include "core/config.h"
#include "vision/stereo_rig.h"

#include <iostream>
#include <opencv2/imgcodecs.hpp>

namespace needlepick::app {
namespace {

std::vector<PointPair> load_pairs(const std::filesystem::path& path) {
  const nlohmann::json doc = load_json_file(path);
  ConfigReader root(doc, path.string());
  std::vector<PointPair> pairs;
  for (ConfigReader& p : root.objects("pairs")) {
    const auto robot = p.fixed_numbers<3>("robot");
    const auto workspace = p.fixed_numbers<3>("workspace");
    p.finish();
    pairs.push_back(
        {Vector3(robot[0], robot[1], robot[2]), Vector3(workspace[0], workspace[1], workspace[2])});
  }
  root.finish();
  return pairs;
}

nlohmann::json register_command(const std::vector<std::string>& raw) {
  const Arguments args(raw, {"pairs", "out", "inlier-threshold"});
  const std::filesystem::path pairs_path = args.required("pairs");
  const std::filesystem::path out = args.required("out");
  RobustRegistrationOptions options;
  if (const auto t = args.optional("inlier-threshold")) {
    const std::vector<double> v = parse_number_list(*t, "--inlier-threshold");
    if (v.size() != 1 || v[0] <= 0.0 || v[0] > 0.1) {
      throw usage_error("--inlier-threshold must be one length in metres in (0, 0.1]");
    }
    options.inlier_threshold_m = v[0];
  }
  const std::vector<PointPair> pairs = load_pairs(pairs_path);
  // Robot points are p_R, workspace points p_W: registering A = R onto B = W gives X_RW.
  const Result<RegistrationResult> r = register_points(pairs, options);
  if (!r) throw CliError("invalid_argument", pairs_path.string() + ": " + r.status().message(), 1);
  save_transform(out, "X_RW", r->X_AB,
                 {{"rms_m", r->rms_m},
                  {"max_m", r->max_m},
                  {"inliers", static_cast<double>(r->inliers.size())},
                  {"pairs", static_cast<double>(pairs.size())}});
  return {{"X_RW", to_row_major(r->X_AB)},
          {"rms_m", r->rms_m},
          {"max_m", r->max_m},
          {"inliers", r->inliers.size()},
          {"outliers", r->outliers},
          {"residuals_m", r->residuals_m},
          {"out", out.string()}};
}

ChessboardSpec parse_board(const Arguments& args) {
  ChessboardSpec board;
  const std::string text = args.required("board");
  const auto x = text.find('x');
  try {
    if (x == std::string::npos) throw std::invalid_argument("no x");
    std::size_t used_cols = 0, used_rows = 0;
    board.cols = std::stoi(text.substr(0, x), &used_cols);
    board.rows = std::stoi(text.substr(x + 1), &used_rows);
    if (used_cols != x || used_rows != text.size() - x - 1) throw std::invalid_argument("junk");
  } catch (const std::exception&) {
    throw usage_error("--board must be COLSxROWS inner corners, e.g. 9x6, got '" + text + "'");
  }
  if (board.cols < 2 || board.rows < 2 || board.cols > 100 || board.rows > 100) {
    throw usage_error("--board: need 2..100 inner corners per side, got '" + text + "'");
  }
  const std::vector<double> sq = parse_number_list(args.required("square"), "--square");
  if (sq.size() != 1 || sq[0] <= 0.0 || sq[0] > 1.0) {
    throw usage_error("--square must be one length in metres in (0, 1]");
  }
  board.square_m = sq[0];
  return board;
}

nlohmann::json stereo_command(const std::vector<std::string>& raw) {
  const Arguments args(raw, {"left", "right", "board", "square", "out", "ros-camera-info"},
                       {"drop-outliers"});
  const ChessboardSpec board = parse_board(args);
  const std::filesystem::path out = args.required("out");
  const auto left = glob_paths(args.required("left"));
  const auto right = glob_paths(args.required("right"));
  if (left.empty()) throw usage_error("--left: no file matches '" + args.required("left") + "'");
  if (right.empty()) throw usage_error("--right: no file matches '" + args.required("right") + "'");
  if (left.size() != right.size()) {
    throw usage_error("--left matches " + std::to_string(left.size()) + " files but --right " +
                      std::to_string(right.size()) + ": images must come in pairs");
  }
  std::vector<StereoImagePair> pairs;
  for (std::size_t i = 0; i < left.size(); ++i) pairs.push_back({left[i], right[i]});
  StereoCalibrationOptions options;
  options.drop_outlier_views = args.has("drop-outliers");
  std::cerr << "calibrate stereo: " << pairs.size() << " pairs, board " << board.cols << "x"
            << board.rows << ", square " << board.square_m << " m\n";
  const Result<StereoCalibration> c = calibrate_stereo(pairs, board, options);
  if (!c) throw status_error(c.status());
  save_stereo_calibration(out, *c, board);
  if (const auto dir = args.optional("ros-camera-info")) save_ros_camera_info(*dir, *c);

  nlohmann::json views = nlohmann::json::array();
  for (const ViewReport& v : c->views) {
    nlohmann::json j = {{"left", v.left}, {"right", v.right}, {"used", v.used}};
    if (!v.rejected_reason.empty()) j["rejected_reason"] = v.rejected_reason;
    if (v.used || v.outlier) {
      j["error_left_px"] = v.error_left_px;
      j["error_right_px"] = v.error_right_px;
      j["outlier"] = v.outlier;
    }
    views.push_back(j);
  }
  return {{"pairs_used", c->pairs_used},
          {"rms_px", c->rms_px},
          {"rms_left_px", c->rms_left_px},
          {"rms_right_px", c->rms_right_px},
          {"baseline_m", c->baseline_m()},
          {"image_size", {c->image_size.width, c->image_size.height}},
          {"views", views},
          {"out", out.string()}};
}

nlohmann::json workspace_command(const std::vector<std::string>& raw) {
  const Arguments args(raw, {"left", "right", "board", "square", "stereo", "out"});
  const ChessboardSpec board = parse_board(args);
  const std::filesystem::path out = args.required("out");
  const std::filesystem::path stereo_path = args.required("stereo");
  const StereoRig rig = StereoRig::load(stereo_path);
  const auto read_image = [&](const std::string& name) {
    const std::string path = args.required(name);
    cv::Mat image = cv::imread(path, cv::IMREAD_COLOR);
    if (image.empty()) throw usage_error("--" + name + ": cannot read image '" + path + "'");
    return image;
  };
  const cv::Mat left = read_image("left");
  const cv::Mat right = args.has("right") ? read_image("right") : cv::Mat();
  const Result<WorkspaceCalibration> c = calibrate_workspace(left, right, rig, board);
  if (!c) throw status_error(c.status());
  std::map<std::string, double> metadata{{"reprojection_rms_px", c->reprojection_rms_px},
                                         {"square_m", board.square_m},
                                         {"board_cols", static_cast<double>(board.cols)},
                                         {"board_rows", static_cast<double>(board.rows)}};
  nlohmann::json result = {{"X_EW", to_row_major(c->X_EW)},
                           {"reprojection_rms_px", c->reprojection_rms_px}};
  if (c->has_stereo_check) {
    metadata["corner_error_mean_m"] = c->corner_error_mean_m;
    metadata["corner_error_max_m"] = c->corner_error_max_m;
    metadata["corner_count"] = c->corner_count;
    result["corner_error_mm"] = {{"mean", c->corner_error_mean_m * 1e3},
                                 {"max", c->corner_error_max_m * 1e3},
                                 {"count", c->corner_count}};
  }
  save_transform(out, "X_EW", c->X_EW, metadata);
  result["out"] = out.string();
  return result;
}

nlohmann::json simulate_command(const std::vector<std::string>& raw) {
  const Arguments args(raw, {"seed", "out", "views", "corners", "scan-points"});
  bench::SimulatedCalibrationOptions options;
  options.seed = static_cast<std::uint64_t>(args.integer("seed", 1, 0, 1LL << 62));
  options.out_dir = args.required("out");
  options.stereo_views = static_cast<int>(args.integer("views", options.stereo_views, 3, 200));
  options.touch_corners = static_cast<int>(args.integer("corners", options.touch_corners, 3, 30));
  options.scan_points = static_cast<int>(args.integer("scan-points", options.scan_points, 9, 5000));
  try {
    return bench::run_simulated_calibration(options);
  } catch (const std::runtime_error& e) {
    throw CliError("internal", e.what(), 1);
  }
}

}  // namespace

std::vector<Subcommand> calibrate_commands() {
  return {
      {"calibrate stereo",
       "needlepick calibrate stereo --left GLOB --right GLOB --board COLSxROWS --square METRES "
       "--out FILE [--drop-outliers] [--ros-camera-info DIR]",
       "Stereo endoscope calibration from chessboard pairs (OpenCV: per-camera calibrateCamera, "
       "stereoCalibrate, stereoRectify); reports RMS per camera and pair, per-view errors and "
       "outlier views, baseline; writes OpenCV YAML (K1 D1 K2 D2 R T E F R1 R2 P1 P2 Q "
       "image_size).",
       stereo_command},
      {"calibrate register",
       "needlepick calibrate register --pairs FILE --out FILE [--inlier-threshold METRES]",
       "Robot base vs workspace X_RW from tool-tip/board-corner pairs "
       "({\"pairs\":[{\"robot\":[x,y,z],\"workspace\":[x,y,z]},…]}) by Horn's closed-form "
       "absolute orientation, robust to gross outliers; writes OpenCV YAML with node X_RW.",
       register_command},
      {"calibrate workspace",
       "needlepick calibrate workspace --left IMG [--right IMG] --board COLSxROWS --square METRES "
       "--stereo FILE --out FILE",
       "Pose X_EW of the workspace board (origin at the first inner corner, x along cols, y along "
       "rows) in the left camera, by solvePnP with the stereo file's left camera; reports the "
       "reprojection RMS and, with --right, triangulated corners against X_EW (mean/max mm); "
       "writes OpenCV YAML with node X_EW.",
       workspace_command},
      {"calibrate simulate",
       "needlepick calibrate simulate [--seed S] --out DIR [--views N] [--corners N] "
       "[--scan-points N]",
       "The whole calibration against firmware_sim with known truth: stereo on rendered 3 mm "
       "boards, X_EW from a rendered 10 mm board, X_RW from the simulated arm (the "
       "configured one, with its systematic error) touching board corners, and the paper's "
       "plane-scan check; prints every figure beside "
       "the paper's and writes DIR/stereo.yaml, DIR/X_EW.yaml, DIR/X_RW.yaml.",
       simulate_command},
  };
}

}  // namespace needlepick::app
