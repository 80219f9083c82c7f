// The workspace W of the simulated scene: up to three perpendicular checkerboard planes meeting
// at W's origin, as in the paper's set-up. The renderer draws the boards, calibration
// touches their corners and the safety judge keeps the instrument out of their planes.
//
// Frame W: origin at the corner where the boards meet; the floor board lies in z_W = 0 and the
// two walls in x_W = 0 and y_W = 0; the free workspace is the octant x, y, z >= 0, so z_W points
// up, away from the floor. Each board has its own frame B (origin at W's origin, x_B and y_B
// along its edges, z_B its normal pointing into the free workspace); squares are indexed (i, j)
// along x_B and y_B, square (0, 0) touching W's origin, dark when i + j is even.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "core/frames.h"

namespace needlepick::sim_world {

struct WorkspaceConfig {
  /// Side of one checkerboard square. Unit: m. Default 0.01 (the paper's 10 mm board).
  double square_size_m = 0.01;
  /// Size of the boards along W's x, y and z axes (each a whole number of squares).
  /// Unit: m. Defaults 0.12, 0.12, 0.10.
  double extent_x_m = 0.12;
  double extent_y_m = 0.12;
  double extent_z_m = 0.10;
  /// Which boards exist. Defaults: all three.
  bool floor = true;   // z_W = 0, spanning x and y
  bool wall_x = true;  // x_W = 0, spanning y and z
  bool wall_y = true;  // y_W = 0, spanning z and x
};

/// Throws std::invalid_argument for non-positive sizes, extents that are not a whole number of
/// squares (at least 2), or no board at all.
void validate(const WorkspaceConfig& config);

/// One checkerboard, expressed in some frame A (W unless a function says otherwise).
struct WorkspacePlane {
  /// "floor", "wall_x" or "wall_y".
  std::string name;
  /// Board frame B in A (see the file comment).
  Pose X_AB = Pose::Identity();
  /// Board size along x_B and y_B. Unit: m.
  double width_m = 0.0;
  double height_m = 0.0;
  double square_size_m = 0.0;

  /// A point on the plane (B's origin) and the unit normal into the free workspace, in A.
  Vector3 point() const { return X_AB.translation(); }
  Vector3 normal() const { return X_AB.linear().col(2); }
  /// Signed distance of p_A from the plane, positive on the free side. Unit: m.
  double signed_distance(const Vector3& p_A) const;
  /// True when the projection of p_A onto the plane falls on the board.
  bool within_extent(const Vector3& p_A) const;
  int squares_x() const;
  int squares_y() const;
  /// Inner corner (i, j) of the board, 1 <= i < squares_x, 1 <= j < squares_y, in A.
  Vector3 inner_corner(int i, int j) const;
  /// Colour of square (i, j): dark when i + j is even.
  static bool is_dark(int i, int j) { return (i + j) % 2 == 0; }
};

/// Each board's four corners (origin, +x, +x+y, +y), in the frame the planes are given in.
std::vector<std::array<Vector3, 4>> board_corners(const std::vector<WorkspacePlane>& planes);

/// The boards of the workspace.
class Workspace {
 public:
  /// Throws std::invalid_argument for an invalid config.
  explicit Workspace(WorkspaceConfig config = {});

  const WorkspaceConfig& config() const { return config_; }
  /// The boards in W.
  const std::vector<WorkspacePlane>& planes_W() const { return planes_W_; }
  /// The boards in frame A, given X_AW (e.g. planes_in(X_RW) for the safety judge in R).
  std::vector<WorkspacePlane> planes_in(const Pose& X_AW) const;
  /// Smallest signed distance of p_W to any board plane whose extent covers it (positive in the
  /// free workspace); +infinity when no board covers the point. Unit: m.
  double clearance(const Vector3& p_W) const;

 private:
  WorkspaceConfig config_;
  std::vector<WorkspacePlane> planes_W_;
};

}  // namespace needlepick::sim_world
