#include "vision/stereo_rig.h"

#include <cmath>
#include <opencv2/calib3d.hpp>
#include <stdexcept>
#include <string>
#include <utility>

#include "core/config.h"

namespace needlepick {
namespace {

using Problem = std::optional<std::pair<std::string, std::string>>;

Problem problem(std::string field, std::string what) {
  return std::make_pair(std::move(field), std::move(what));
}

bool is_valid_distortion_count(int n) { return n == 4 || n == 5 || n == 8 || n == 12 || n == 14; }

bool all_finite(const cv::Mat& m) { return cv::checkRange(m, true, nullptr, -1e300, 1e300); }

template <int R, int C>
bool all_finite(const cv::Matx<double, R, C>& m) {
  for (int i = 0; i < R * C; ++i) {
    if (!std::isfinite(m.val[i])) return false;
  }
  return true;
}

Problem check_camera_matrix(const std::string& name, const cv::Matx33d& K) {
  if (!all_finite(K)) return problem(name, "contains a non-finite value");
  if (!(K(0, 0) > 0.0) || !(K(1, 1) > 0.0)) return problem(name, "focal length must be positive");
  if (K(1, 0) != 0.0 || K(2, 0) != 0.0 || K(2, 1) != 0.0 || std::abs(K(2, 2) - 1.0) > 1e-9) {
    return problem(name, "is not a camera matrix [fx s cx; 0 fy cy; 0 0 1]");
  }
  return std::nullopt;
}

Problem check_distortion(const std::string& name, const cv::Mat& D) {
  if (D.empty() || (D.rows != 1 && D.cols != 1) ||
      !is_valid_distortion_count(static_cast<int>(D.total()))) {
    return problem(name, "must have 4, 5, 8, 12 or 14 coefficients");
  }
  if (!all_finite(D)) return problem(name, "contains a non-finite value");
  return std::nullopt;
}

Problem validate(const cv::Matx33d& K1, const cv::Mat& D1, const cv::Matx33d& K2, const cv::Mat& D2,
                 const cv::Matx33d& R, const cv::Vec3d& T, cv::Size size) {
  if (auto p = check_camera_matrix("K1", K1)) return p;
  if (auto p = check_distortion("D1", D1)) return p;
  if (auto p = check_camera_matrix("K2", K2)) return p;
  if (auto p = check_distortion("D2", D2)) return p;
  if (!all_finite(R)) return problem("R", "contains a non-finite value");
  Rotation R_eigen;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) R_eigen(r, c) = R(r, c);
  }
  if (!is_rotation(R_eigen, 1e-6)) return problem("R", "is not a rotation matrix");
  if (!std::isfinite(T[0]) || !std::isfinite(T[1]) || !std::isfinite(T[2])) {
    return problem("T", "contains a non-finite value");
  }
  if (cv::norm(T) < 1e-5) return problem("T", "baseline is zero (below 0.01 mm)");
  if (size.width <= 0 || size.height <= 0) return problem("image_size", "must be positive");
  return std::nullopt;
}

StereoRectification compute_rectification(const cv::Matx33d& K1, const cv::Mat& D1,
                                          const cv::Matx33d& K2, const cv::Mat& D2,
                                          const cv::Matx33d& R, const cv::Vec3d& T, cv::Size size) {
  cv::Mat R1, R2, P1, P2, Q;
  cv::stereoRectify(K1, D1, K2, D2, size, R, T, R1, R2, P1, P2, Q, cv::CALIB_ZERO_DISPARITY, 0.0);
  StereoRectification rect;
  rect.R1 = cv::Matx33d(R1);
  rect.R2 = cv::Matx33d(R2);
  rect.P1 = cv::Matx34d(P1);
  rect.P2 = cv::Matx34d(P2);
  rect.Q = cv::Matx44d(Q);
  return rect;
}

cv::Mat as_row_double(const cv::Mat& m) {
  cv::Mat out;
  m.reshape(1, 1).convertTo(out, CV_64F);
  return out;
}

/// Reader of one FileStorage file that names the file and field in every error.
class YamlReader {
 public:
  YamlReader(const cv::FileStorage& fs, std::string file) : fs_(fs), file_(std::move(file)) {}

  bool has(const std::string& name) const {
    const cv::FileNode n = fs_[name];
    return !n.empty() && !n.isNone();
  }

  cv::Mat matrix(const std::string& name, int rows, int cols) const {
    cv::Mat m = read_matrix(name);
    if (m.rows != rows || m.cols != cols) {
      fail(name, "must be " + std::to_string(rows) + "x" + std::to_string(cols) + ", is " +
                     std::to_string(m.rows) + "x" + std::to_string(m.cols));
    }
    if (!all_finite(m)) fail(name, "contains a non-finite value");
    return m;
  }

  cv::Mat vector_any(const std::string& name) const { return read_matrix(name); }

  cv::Size size(const std::string& name) const {
    const cv::FileNode n = node(name);
    double w = 0.0;
    double h = 0.0;
    if (n.isSeq() && n.size() == 2 && (n[0].isReal() || n[0].isInt()) &&
        (n[1].isReal() || n[1].isInt())) {
      w = static_cast<double>(n[0]);
      h = static_cast<double>(n[1]);
    } else {
      cv::Mat m;
      try {
        n >> m;
      } catch (const cv::Exception&) {
        m.release();
      }
      if (m.total() != 2) fail(name, "must be [width, height]");
      cv::Mat d = as_row_double(m);
      w = d.at<double>(0);
      h = d.at<double>(1);
    }
    if (!(w >= 1.0 && h >= 1.0 && w <= 1e5 && h <= 1e5) || w != std::floor(w) ||
        h != std::floor(h)) {
      fail(name, "must be two positive integers [width, height]");
    }
    return {static_cast<int>(w), static_cast<int>(h)};
  }

  [[noreturn]] void fail(const std::string& field, const std::string& what) const {
    throw ConfigError(file_, field, what);
  }

 private:
  cv::FileNode node(const std::string& name) const {
    const cv::FileNode n = fs_[name];
    if (n.empty() || n.isNone()) fail(name, "is missing");
    return n;
  }

  cv::Mat read_matrix(const std::string& name) const {
    const cv::FileNode n = node(name);
    cv::Mat m;
    try {
      n >> m;
    } catch (const cv::Exception& e) {
      fail(name, std::string("is not a matrix: ") + e.what());
    }
    if (m.empty()) fail(name, "is not a matrix (expected an opencv-matrix node)");
    if (m.channels() != 1) fail(name, "must be a single-channel matrix");
    cv::Mat d;
    m.convertTo(d, CV_64F);
    return d;
  }

  const cv::FileStorage& fs_;
  std::string file_;
};

}  // namespace

StereoRig::StereoRig(const cv::Matx33d& K1, const cv::Mat& D1, const cv::Matx33d& K2,
                     const cv::Mat& D2, const cv::Matx33d& R_FE, const cv::Vec3d& t_FE,
                     cv::Size image_size, std::optional<StereoRectification> rectification)
    : K1_(K1), K2_(K2), R_FE_(R_FE), t_FE_(t_FE), image_size_(image_size) {
  if (auto p = validate(K1, D1, K2, D2, R_FE, t_FE, image_size)) {
    throw std::invalid_argument("stereo rig: " + p->first + ": " + p->second);
  }
  D1_ = as_row_double(D1);
  D2_ = as_row_double(D2);
  rectification_ = rectification
                       ? *rectification
                       : compute_rectification(K1_, D1_, K2_, D2_, R_FE_, t_FE_, image_size_);
  const cv::Matx33d t_cross(0.0, -t_FE_[2], t_FE_[1], t_FE_[2], 0.0, -t_FE_[0], -t_FE_[1], t_FE_[0],
                            0.0);
  F_ = K2_.inv().t() * t_cross * R_FE_ * K1_.inv();
  F_ *= 1.0 / cv::norm(F_);
  P_left_ = K1_ * cv::Matx34d::eye();
  cv::Matx34d Rt;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) Rt(r, c) = R_FE_(r, c);
    Rt(r, 3) = t_FE_[r];
  }
  P_right_ = K2_ * Rt;
  cv::Rodrigues(R_FE_, rvec_FE_);
}

StereoRig StereoRig::load(const std::filesystem::path& path,
                          std::optional<cv::Size> expected_size) {
  const std::string file = path.string();
  if (!std::filesystem::exists(path)) throw ConfigError(file, "", "file does not exist");
  cv::FileStorage fs;
  try {
    if (!fs.open(file, cv::FileStorage::READ)) {
      throw ConfigError(file, "", "cannot open as OpenCV FileStorage");
    }
  } catch (const cv::Exception& e) {
    throw ConfigError(file, "", std::string("cannot parse: ") + e.what());
  }
  const YamlReader in(fs, file);
  const cv::Matx33d K1(in.matrix("K1", 3, 3));
  const cv::Mat D1 = in.vector_any("D1");
  const cv::Matx33d K2(in.matrix("K2", 3, 3));
  const cv::Mat D2 = in.vector_any("D2");
  const cv::Matx33d R(in.matrix("R", 3, 3));
  cv::Mat T_mat = in.vector_any("T");
  if (T_mat.total() != 3 || (T_mat.rows != 1 && T_mat.cols != 1)) in.fail("T", "must be 3x1");
  if (!all_finite(T_mat)) in.fail("T", "contains a non-finite value");
  const cv::Vec3d T(T_mat.at<double>(0), T_mat.at<double>(1), T_mat.at<double>(2));
  const cv::Size size = in.size("image_size");
  if (auto p = validate(K1, D1, K2, D2, R, T, size)) in.fail(p->first, p->second);
  if (expected_size && *expected_size != size) {
    in.fail("image_size", "is " + std::to_string(size.width) + "x" + std::to_string(size.height) +
                              " but the images are " + std::to_string(expected_size->width) + "x" +
                              std::to_string(expected_size->height));
  }

  std::optional<StereoRectification> rect;
  const bool any_rect = in.has("R1") || in.has("R2") || in.has("P1") || in.has("P2") || in.has("Q");
  if (any_rect) {
    // Partial rectification data would mix two calibrations; all five or none.
    StereoRectification r;
    r.R1 = cv::Matx33d(in.matrix("R1", 3, 3));
    r.R2 = cv::Matx33d(in.matrix("R2", 3, 3));
    r.P1 = cv::Matx34d(in.matrix("P1", 3, 4));
    r.P2 = cv::Matx34d(in.matrix("P2", 3, 4));
    r.Q = cv::Matx44d(in.matrix("Q", 4, 4));
    for (const auto& [name, M] : {std::pair<const char*, const cv::Matx33d*>{"R1", &r.R1},
                                  std::pair<const char*, const cv::Matx33d*>{"R2", &r.R2}}) {
      Rotation Re;
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) Re(i, j) = (*M)(i, j);
      }
      if (!is_rotation(Re, 1e-6)) in.fail(name, "is not a rotation matrix");
    }
    if (!(r.P1(0, 0) > 0.0) || !(r.P2(0, 0) > 0.0)) {
      in.fail(!(r.P1(0, 0) > 0.0) ? "P1" : "P2", "focal length must be positive");
    }
    rect = r;
  }
  return StereoRig(K1, D1, K2, D2, R, T, size, rect);
}

void StereoRig::save(const std::filesystem::path& path) const {
  cv::FileStorage fs(path.string(), cv::FileStorage::WRITE);
  if (!fs.isOpened()) throw std::runtime_error("cannot write " + path.string());
  fs.writeComment(
      "needlepick stereo calibration. E = left camera, F = right camera; R, T as "
      "cv::stereoCalibrate: p_F = R*p_E + T (metres). K in pixels.");
  fs << "image_size" << image_size_;
  fs << "K1" << cv::Mat(K1_) << "D1" << D1_;
  fs << "K2" << cv::Mat(K2_) << "D2" << D2_;
  fs << "R" << cv::Mat(R_FE_) << "T" << cv::Mat(t_FE_);
  fs << "R1" << cv::Mat(rectification_.R1) << "R2" << cv::Mat(rectification_.R2);
  fs << "P1" << cv::Mat(rectification_.P1) << "P2" << cv::Mat(rectification_.P2);
  fs << "Q" << cv::Mat(rectification_.Q);
  fs << "baseline_m" << baseline_m();
}

Pose StereoRig::X_FE() const {
  Pose X = Pose::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) X.linear()(r, c) = R_FE_(r, c);
    X.translation()[r] = t_FE_[r];
  }
  return X;
}

void StereoRig::rectification_maps(Eye eye, cv::Mat& map_x, cv::Mat& map_y, int map_type) const {
  const bool left = eye == Eye::kLeft;
  cv::initUndistortRectifyMap(K(eye), D(eye), left ? rectification_.R1 : rectification_.R2,
                              left ? rectification_.P1 : rectification_.P2, image_size_, map_type,
                              map_x, map_y);
}

void StereoRig::project(Eye eye, const std::vector<cv::Point3d>& p_E,
                        std::vector<cv::Point2d>& px) const {
  if (p_E.empty()) {
    px.clear();
    return;
  }
  if (eye == Eye::kLeft) {
    cv::projectPoints(p_E, cv::Vec3d(0.0, 0.0, 0.0), cv::Vec3d(0.0, 0.0, 0.0), K1_, D1_, px);
  } else {
    cv::projectPoints(p_E, rvec_FE_, t_FE_, K2_, D2_, px);
  }
}

cv::Point2d StereoRig::project(Eye eye, const Vector3& p_E) const {
  std::vector<cv::Point2d> px;
  project(eye, {cv::Point3d(p_E.x(), p_E.y(), p_E.z())}, px);
  return px.front();
}

double StereoRig::depth_m(Eye eye, const Vector3& p_E) const {
  if (eye == Eye::kLeft) return p_E.z();
  return R_FE_(2, 0) * p_E.x() + R_FE_(2, 1) * p_E.y() + R_FE_(2, 2) * p_E.z() + t_FE_[2];
}

void StereoRig::undistort(Eye eye, const std::vector<cv::Point2d>& px,
                          std::vector<cv::Point2d>& out) const {
  if (px.empty()) {
    out.clear();
    return;
  }
  // OpenCV's default is 5 fixed iterations, which leaves ~1e-3 px on a strongly distorted
  // periphery; iterate to convergence instead.
  cv::undistortPoints(
      px, out, K(eye), D(eye), cv::noArray(), K(eye),
      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-12));
}

void StereoRig::rectify(Eye eye, const std::vector<cv::Point2d>& px,
                        std::vector<cv::Point2d>& out) const {
  if (px.empty()) {
    out.clear();
    return;
  }
  const bool left = eye == Eye::kLeft;
  cv::undistortPoints(
      px, out, K(eye), D(eye), left ? rectification_.R1 : rectification_.R2,
      left ? rectification_.P1 : rectification_.P2,
      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-12));
}

}  // namespace needlepick
