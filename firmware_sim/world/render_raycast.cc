#include "firmware_sim/world/render_raycast.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace needlepick::sim_world {

EyeRays::EyeRays(const StereoRig& rig, Eye eye) : size_(rig.image_size()) {
  // One node beyond every edge so that sub-samples at the border interpolate, never
  // extrapolate.
  nodes_x_ = size_.width / kStep_px + 3;
  nodes_y_ = size_.height / kStep_px + 3;
  std::vector<cv::Point2d> px;
  px.reserve(static_cast<std::size_t>(nodes_x_) * static_cast<std::size_t>(nodes_y_));
  for (int j = 0; j < nodes_y_; ++j) {
    for (int i = 0; i < nodes_x_; ++i) {
      px.emplace_back((i - 1) * kStep_px, (j - 1) * kStep_px);
    }
  }
  std::vector<cv::Point2d> undistorted;
  rig.undistort(eye, px, undistorted);
  const cv::Matx33d K_inv = rig.K(eye).inv();
  grid_.resize(undistorted.size());
  for (std::size_t k = 0; k < undistorted.size(); ++k) {
    const cv::Vec3d r = K_inv * cv::Vec3d(undistorted[k].x, undistorted[k].y, 1.0);
    grid_[k] = cv::Vec2d(r[0] / r[2], r[1] / r[2]);
  }
}

cv::Vec2d EyeRays::at(double u, double v) const {
  const double gx = u / kStep_px + 1.0;
  const double gy = v / kStep_px + 1.0;
  const int i = std::clamp(static_cast<int>(std::floor(gx)), 0, nodes_x_ - 2);
  const int j = std::clamp(static_cast<int>(std::floor(gy)), 0, nodes_y_ - 2);
  const double fx = gx - i;
  const double fy = gy - j;
  const std::size_t k = static_cast<std::size_t>(j) * static_cast<std::size_t>(nodes_x_) +
                        static_cast<std::size_t>(i);
  const std::size_t nx = static_cast<std::size_t>(nodes_x_);
  return (1.0 - fy) * ((1.0 - fx) * grid_[k] + fx * grid_[k + 1]) +
         fy * ((1.0 - fx) * grid_[k + nx] + fx * grid_[k + nx + 1]);
}

namespace {

// A board prepared for intersection: everything expressed so that a ray d = (x, y, 1) costs a
// few dot products.
struct PreparedBoard {
  Vector3 normal;
  double n_dot_origin = 0.0;
  Vector3 x_axis;
  Vector3 y_axis;
  double x_dot_origin = 0.0;
  double y_dot_origin = 0.0;
  const RayBoard* board = nullptr;
};

// What a ray sees: the board it hits and its albedo there, coded so that two rays with the
// same code see the same uniform patch (same board, same square or border).
struct Hit {
  double grey = 0.0;  // albedo * cos(incidence) * falloff; 0 for the background
  long code = -1;     // -1: background
};

Hit albedo_at(const RayBoard& b, std::size_t board, double u, double v) {
  Hit h;
  const long base = static_cast<long>(board) << 40;
  if (u >= b.u_min_m && u < b.u_max_m && v >= b.v_min_m && v < b.v_max_m) {
    const auto a = static_cast<long>(std::floor((u - b.u_min_m) / b.square_m));
    const auto c = static_cast<long>(std::floor((v - b.v_min_m) / b.square_m));
    h.grey = (a + c) % 2 == 0 ? b.dark_albedo : b.light_albedo;
    h.code = base + (a << 20) + c + 2;
    return h;
  }
  if (b.border_m > 0.0 && u >= b.u_min_m - b.border_m && u < b.u_max_m + b.border_m &&
      v >= b.v_min_m - b.border_m && v < b.v_max_m + b.border_m) {
    h.grey = b.border_albedo;
    h.code = base + 1;
    return h;
  }
  h.grey = -1.0;
  return h;
}

class Caster {
 public:
  Caster(const EyeRays& rays, const std::vector<RayBoard>& boards, const RayLight& light)
      : rays_(rays), light_(light) {
    prepared_.reserve(boards.size());
    for (const RayBoard& b : boards) {
      PreparedBoard p;
      const Vector3 o = b.X_CP.translation();
      p.normal = b.X_CP.linear().col(2);
      p.n_dot_origin = p.normal.dot(o);
      p.x_axis = b.X_CP.linear().col(0);
      p.y_axis = b.X_CP.linear().col(1);
      p.x_dot_origin = p.x_axis.dot(o);
      p.y_dot_origin = p.y_axis.dot(o);
      p.board = &b;
      prepared_.push_back(p);
    }
  }

  Hit cast(double u_px, double v_px) const {
    const cv::Vec2d r = rays_.at(u_px, v_px);
    const Vector3 d(r[0], r[1], 1.0);
    double best_t = std::numeric_limits<double>::infinity();
    Hit best;
    const PreparedBoard* best_board = nullptr;
    for (std::size_t i = 0; i < prepared_.size(); ++i) {
      const PreparedBoard& p = prepared_[i];
      const double n_dot_d = p.normal.dot(d);
      if (std::abs(n_dot_d) < 1e-12) continue;
      const double t = p.n_dot_origin / n_dot_d;
      if (!(t > 0.0) || t >= best_t) continue;
      const double u = t * p.x_axis.dot(d) - p.x_dot_origin;
      const double v = t * p.y_axis.dot(d) - p.y_dot_origin;
      const Hit h = albedo_at(*p.board, i, u, v);
      if (h.grey < 0.0) continue;
      best_t = t;
      best = h;
      best_board = &p;
    }
    if (best_board == nullptr) return {};
    const Vector3 hit = best_t * d;
    const Vector3 to_light = light_.p_C_light - hit;
    const double dist = to_light.norm();
    const double cos_incidence = std::abs(best_board->normal.dot(to_light)) / dist;
    const double ratio = light_.reference_distance_m / dist;
    best.grey *= cos_incidence * std::min(ratio * ratio, light_.max_falloff);
    return best;
  }

 private:
  const EyeRays& rays_;
  const RayLight& light_;
  std::vector<PreparedBoard> prepared_;
};

}  // namespace

void raycast_boards(const EyeRays& rays, const std::vector<RayBoard>& boards, const RayLight& light,
                    const cv::Vec3d& background_bgr, int supersampling, cv::Mat& out) {
  const cv::Size size = rays.image_size();
  out.create(size, CV_8UC3);
  const Caster caster(rays, boards, light);
  const int s = std::max(1, supersampling);
  const double inv_samples = 1.0 / (s * s);
  const double scale = 255.0 * light.gain;
  // What each pixel corner sees: a pixel whose four corners see the same patch is uniform
  // (the squares are many pixels wide) and needs a single ray; only pixels on an edge are
  // supersampled.
  const int cols = size.width + 1;
  std::vector<long> above(static_cast<std::size_t>(cols));
  std::vector<long> below(static_cast<std::size_t>(cols));
  for (int x = 0; x < cols; ++x)
    above[static_cast<std::size_t>(x)] = caster.cast(x - 0.5, -0.5).code;
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < cols; ++x) {
      below[static_cast<std::size_t>(x)] = caster.cast(x - 0.5, y + 0.5).code;
    }
    auto* row = out.ptr<cv::Vec3b>(y);
    for (int x = 0; x < size.width; ++x) {
      const auto i = static_cast<std::size_t>(x);
      const bool uniform =
          above[i] == above[i + 1] && above[i] == below[i] && above[i] == below[i + 1];
      double grey = 0.0;
      double background = 0.0;
      if (uniform || s == 1) {
        const Hit h = caster.cast(x, y);
        grey = h.grey;
        background = h.code < 0 ? 1.0 : 0.0;
      } else {
        // N-rooks pattern: the s*s samples take s*s distinct columns and rows, so an edge
        // close to horizontal or vertical is resolved to 1/s^2 px instead of 1/s (a regular
        // grid would bias sub-pixel corners by up to 1/(2s) px).
        for (int sy = 0; sy < s; ++sy) {
          for (int sx = 0; sx < s; ++sx) {
            const Hit h = caster.cast(x - 0.5 + (sx + (sy + 0.5) / s) / s,
                                      y - 0.5 + (sy + (sx + 0.5) / s) / s);
            grey += h.grey;
            if (h.code < 0) background += 1.0;
          }
        }
        grey *= inv_samples;
        background *= inv_samples;
      }
      for (int c = 0; c < 3; ++c) {
        row[x][c] = cv::saturate_cast<uchar>(scale * grey + background * background_bgr[c]);
      }
    }
    std::swap(above, below);
  }
}

}  // namespace needlepick::sim_world
