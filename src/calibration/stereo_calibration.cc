#include "calibration/stereo_calibration.h"

#include <glob.h>

#include <algorithm>
#include <fstream>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <stdexcept>

namespace needlepick {
namespace {

struct Detection {
  bool found = false;
  std::vector<cv::Point2f> corners;
  cv::Size size;
  std::string problem;
};

Detection detect(const std::filesystem::path& path, const ChessboardSpec& board) {
  Detection d;
  const cv::Mat image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
  if (image.empty()) {
    d.problem = "cannot read " + path.string();
    return d;
  }
  d.size = image.size();
  d.found = find_chessboard_corners(image, board, d.corners);
  if (!d.found) {
    d.problem = "board not found in " + path.filename().string();
    return d;
  }
  return d;
}

std::vector<cv::Point3f> board_points(const ChessboardSpec& board) {
  std::vector<cv::Point3f> p;
  for (int i = 0; i < board.rows; ++i) {
    for (int j = 0; j < board.cols; ++j) {
      p.emplace_back(static_cast<float>(j * board.square_m), static_cast<float>(i * board.square_m),
                     0.0f);
    }
  }
  return p;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

bool find_chessboard_corners(const cv::Mat& grey, const ChessboardSpec& board,
                             std::vector<cv::Point2f>& corners) {
  const cv::Size pattern(board.cols, board.rows);
  // FAST_CHECK can miss low-contrast boards, and histogram normalisation hurts dim, grazing views
  // under an endoscope's light falloff: the searches go from the quickest to the most tolerant.
  // Not findChessboardCornersSB: it accepts part of a larger board, so a wrong --board would
  // pass unnoticed.
  const int kFlagSets[] = {
      cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_FAST_CHECK,
      cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE, cv::CALIB_CB_ADAPTIVE_THRESH};
  bool found = false;
  for (const int flags : kFlagSets) {
    found = cv::findChessboardCorners(grey, pattern, corners, flags);
    if (found) break;
  }
  if (!found) return false;
  // A window wider than a square pulls the refinement towards the next corner's edges: keep it
  // within 40 % of the smallest spacing between neighbours, and at most OpenCV's usual 11.
  const auto corner = [&](int i, int j) {
    return corners[static_cast<std::size_t>(j * board.cols + i)];
  };
  double spacing = std::numeric_limits<double>::infinity();
  for (int j = 0; j < board.rows; ++j) {
    for (int i = 0; i < board.cols; ++i) {
      if (i + 1 < board.cols) {
        spacing = std::min(spacing, cv::norm(corner(i + 1, j) - corner(i, j)));
      }
      if (j + 1 < board.rows) {
        spacing = std::min(spacing, cv::norm(corner(i, j + 1) - corner(i, j)));
      }
    }
  }
  const int half_window = std::clamp(static_cast<int>(0.4 * spacing), 2, 11);
  cv::cornerSubPix(grey, corners, cv::Size(half_window, half_window), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 40, 0.001));
  return true;
}

double StereoCalibration::baseline_m() const { return T.empty() ? 0.0 : cv::norm(T); }

std::vector<std::filesystem::path> glob_paths(const std::string& pattern) {
  glob_t g{};
  std::vector<std::filesystem::path> out;
  if (::glob(pattern.c_str(), 0, nullptr, &g) == 0) {
    for (std::size_t i = 0; i < g.gl_pathc; ++i) out.emplace_back(g.gl_pathv[i]);
  }
  ::globfree(&g);
  std::sort(out.begin(), out.end());
  return out;
}

Result<StereoCalibration> calibrate_stereo(const std::vector<StereoImagePair>& pairs,
                                           const ChessboardSpec& board,
                                           const StereoCalibrationOptions& options) {
  if (board.cols < 2 || board.rows < 2 || !(board.square_m > 0.0)) {
    return Status{StatusCode::kInvalidArgument,
                  "board needs at least 2x2 inner corners and a "
                  "positive square size"};
  }
  StereoCalibration c;
  std::vector<std::vector<cv::Point2f>> left_points, right_points;
  std::vector<std::size_t> used_index;
  for (const StereoImagePair& pair : pairs) {
    ViewReport v;
    v.left = pair.left.string();
    v.right = pair.right.string();
    const Detection l = detect(pair.left, board);
    const Detection r = detect(pair.right, board);
    if (!l.found || !r.found) {
      v.rejected_reason = !l.found ? l.problem : r.problem;
      if (!l.found && !r.found) v.rejected_reason = l.problem + " and " + r.problem;
    } else if (l.size != r.size) {
      v.rejected_reason = "left and right images differ in size";
    } else if (!c.image_size.empty() && l.size != c.image_size) {
      v.rejected_reason = "image size differs from the first pair's";
    } else {
      c.image_size = l.size;
      v.used = true;
      left_points.push_back(l.corners);
      right_points.push_back(r.corners);
      used_index.push_back(c.views.size());
    }
    c.views.push_back(v);
  }
  if (left_points.size() < 3) {
    std::string why;
    for (const ViewReport& v : c.views) {
      if (!v.used) why += (why.empty() ? "" : "; ") + v.rejected_reason;
    }
    return Status{StatusCode::kInvalidArgument,
                  "need at least 3 pairs with the board found in both images, got " +
                      std::to_string(left_points.size()) + (why.empty() ? "" : " (" + why + ")")};
  }

  auto run = [&](StereoCalibration& out) {
    const std::vector<std::vector<cv::Point3f>> object(left_points.size(), board_points(board));
    std::vector<cv::Mat> rv, tv;
    cv::Mat std_in, std_ex, per_view_l, per_view_r;
    out.K1 = cv::Mat();
    out.K2 = cv::Mat();
    out.rms_left_px = cv::calibrateCamera(object, left_points, out.image_size, out.K1, out.D1, rv,
                                          tv, std_in, std_ex, per_view_l);
    out.rms_right_px = cv::calibrateCamera(object, right_points, out.image_size, out.K2, out.D2, rv,
                                           tv, std_in, std_ex, per_view_r);
    out.rms_px = cv::stereoCalibrate(
        object, left_points, right_points, out.K1, out.D1, out.K2, out.D2, out.image_size, out.R,
        out.T, out.E, out.F, cv::CALIB_USE_INTRINSIC_GUESS,
        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-6));
    cv::stereoRectify(out.K1, out.D1, out.K2, out.D2, out.image_size, out.R, out.T, out.R1, out.R2,
                      out.P1, out.P2, out.Q, cv::CALIB_ZERO_DISPARITY, 0);
    return std::make_pair(per_view_l, per_view_r);
  };

  try {
    auto [per_l, per_r] = run(c);
    std::vector<double> errors;
    for (std::size_t k = 0; k < used_index.size(); ++k) {
      ViewReport& v = c.views[used_index[k]];
      v.error_left_px = per_l.at<double>(static_cast<int>(k));
      v.error_right_px = per_r.at<double>(static_cast<int>(k));
      errors.push_back(std::max(v.error_left_px, v.error_right_px));
    }
    const double m = median(errors);
    bool any_outlier = false;
    for (std::size_t k = 0; k < used_index.size(); ++k) {
      ViewReport& v = c.views[used_index[k]];
      v.outlier = errors[k] > options.outlier_factor * m;
      any_outlier = any_outlier || v.outlier;
    }
    if (options.drop_outlier_views && any_outlier) {
      std::vector<std::vector<cv::Point2f>> l2, r2;
      for (std::size_t k = 0; k < used_index.size(); ++k) {
        ViewReport& v = c.views[used_index[k]];
        if (v.outlier) {
          v.used = false;
          v.rejected_reason = "dropped as an outlier view";
        } else {
          l2.push_back(left_points[k]);
          r2.push_back(right_points[k]);
        }
      }
      if (l2.size() >= 3) {
        left_points = l2;
        right_points = r2;
        run(c);
      }
    }
  } catch (const cv::Exception& e) {
    return Status{StatusCode::kInvalidArgument,
                  std::string("OpenCV calibration failed: ") + e.what()};
  }
  c.pairs_used = static_cast<int>(left_points.size());
  return c;
}

void save_stereo_calibration(const std::filesystem::path& path, const StereoCalibration& c,
                             const ChessboardSpec& board) {
  cv::FileStorage fs;
  if (!fs.open(path.string(), cv::FileStorage::WRITE | cv::FileStorage::FORMAT_YAML)) {
    throw std::runtime_error("cannot write " + path.string());
  }
  fs << "image_size" << c.image_size;
  fs << "K1" << c.K1 << "D1" << c.D1 << "K2" << c.K2 << "D2" << c.D2;
  fs << "R" << c.R << "T" << c.T << "E" << c.E << "F" << c.F;
  fs << "R1" << c.R1 << "R2" << c.R2 << "P1" << c.P1 << "P2" << c.P2 << "Q" << c.Q;
  fs << "rms_px" << c.rms_px << "rms_left_px" << c.rms_left_px << "rms_right_px" << c.rms_right_px;
  fs << "pairs_used" << c.pairs_used << "baseline_m" << c.baseline_m();
  fs << "board_cols" << board.cols << "board_rows" << board.rows << "square_m" << board.square_m;
  fs.release();
}

void save_ros_camera_info(const std::filesystem::path& dir, const StereoCalibration& c) {
  auto row_major = [](const cv::Mat& m) {
    std::ostringstream s;
    s << "[";
    cv::Mat d;
    m.convertTo(d, CV_64F);
    for (int i = 0; i < d.rows * d.cols; ++i) {
      s << (i ? ", " : "") << d.at<double>(i / d.cols, i % d.cols);
    }
    s << "]";
    return s.str();
  };
  auto write = [&](const std::string& name, const cv::Mat& K, const cv::Mat& D, const cv::Mat& R,
                   const cv::Mat& P) {
    std::ofstream out(dir / (name + ".yaml"));
    if (!out) throw std::runtime_error("cannot write " + (dir / (name + ".yaml")).string());
    out.precision(17);
    out << "image_width: " << c.image_size.width << "\n"
        << "image_height: " << c.image_size.height << "\n"
        << "camera_name: " << name << "\n"
        << "camera_matrix:\n  rows: 3\n  cols: 3\n  data: " << row_major(K) << "\n"
        << "distortion_model: plumb_bob\n"
        << "distortion_coefficients:\n  rows: 1\n  cols: " << D.total()
        << "\n  data: " << row_major(D.reshape(1, 1)) << "\n"
        << "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: " << row_major(R) << "\n"
        << "projection_matrix:\n  rows: 3\n  cols: 4\n  data: " << row_major(P) << "\n";
  };
  std::filesystem::create_directories(dir);
  write("left", c.K1, c.D1, c.R1, c.P1);
  write("right", c.K2, c.D2, c.R2, c.P2);
}

}  // namespace needlepick
