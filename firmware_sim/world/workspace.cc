#include "firmware_sim/world/workspace.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <utility>

namespace needlepick::sim_world {
namespace {

bool whole_squares(double extent, double square) {
  const double n = extent / square;
  return n >= 2.0 - 1e-9 && std::abs(n - std::round(n)) < 1e-6;
}

WorkspacePlane make_plane(std::string name, const Vector3& x_W, const Vector3& y_W, double width,
                          double height, double square) {
  WorkspacePlane p;
  p.name = std::move(name);
  p.X_AB.linear().col(0) = x_W;
  p.X_AB.linear().col(1) = y_W;
  p.X_AB.linear().col(2) = x_W.cross(y_W);
  p.width_m = width;
  p.height_m = height;
  p.square_size_m = square;
  return p;
}

}  // namespace

void validate(const WorkspaceConfig& c) {
  if (!(c.square_size_m > 0.0)) throw std::invalid_argument("workspace square_size_m must be > 0");
  for (double e : {c.extent_x_m, c.extent_y_m, c.extent_z_m}) {
    if (!(e > 0.0) || !whole_squares(e, c.square_size_m)) {
      throw std::invalid_argument(
          "workspace extents must be a whole number (>= 2) of checkerboard squares");
    }
  }
  if (!c.floor && !c.wall_x && !c.wall_y) {
    throw std::invalid_argument("workspace needs at least one board");
  }
}

double WorkspacePlane::signed_distance(const Vector3& p_A) const {
  return normal().dot(p_A - point());
}

bool WorkspacePlane::within_extent(const Vector3& p_A) const {
  const Vector3 p_B = X_AB.inverse() * p_A;
  return p_B.x() >= 0.0 && p_B.x() <= width_m && p_B.y() >= 0.0 && p_B.y() <= height_m;
}

int WorkspacePlane::squares_x() const {
  return static_cast<int>(std::lround(width_m / square_size_m));
}

int WorkspacePlane::squares_y() const {
  return static_cast<int>(std::lround(height_m / square_size_m));
}

Vector3 WorkspacePlane::inner_corner(int i, int j) const {
  return X_AB * Vector3(i * square_size_m, j * square_size_m, 0.0);
}

Workspace::Workspace(WorkspaceConfig config) : config_(config) {
  validate(config_);
  const double sq = config_.square_size_m;
  // Axes chosen so that every board normal (x_B cross y_B) points into the free octant.
  if (config_.floor) {
    planes_W_.push_back(make_plane("floor", Vector3::UnitX(), Vector3::UnitY(), config_.extent_x_m,
                                   config_.extent_y_m, sq));
  }
  if (config_.wall_x) {
    planes_W_.push_back(make_plane("wall_x", Vector3::UnitY(), Vector3::UnitZ(), config_.extent_y_m,
                                   config_.extent_z_m, sq));
  }
  if (config_.wall_y) {
    planes_W_.push_back(make_plane("wall_y", Vector3::UnitZ(), Vector3::UnitX(), config_.extent_z_m,
                                   config_.extent_x_m, sq));
  }
}

std::vector<WorkspacePlane> Workspace::planes_in(const Pose& X_AW) const {
  std::vector<WorkspacePlane> out = planes_W_;
  for (WorkspacePlane& p : out) p.X_AB = X_AW * p.X_AB;
  return out;
}

double Workspace::clearance(const Vector3& p_W) const {
  double best = std::numeric_limits<double>::infinity();
  for (const WorkspacePlane& p : planes_W_) {
    if (p.within_extent(p_W)) best = std::min(best, p.signed_distance(p_W));
  }
  return best;
}

std::vector<std::array<Vector3, 4>> board_corners(const std::vector<WorkspacePlane>& planes) {
  std::vector<std::array<Vector3, 4>> out;
  for (const WorkspacePlane& p : planes) {
    const Vector3 u = p.X_AB.linear().col(0) * p.width_m;
    const Vector3 v = p.X_AB.linear().col(1) * p.height_m;
    const Vector3 o = p.X_AB.translation();
    out.push_back({o, o + u, o + u + v, o + v});
  }
  return out;
}

}  // namespace needlepick::sim_world
