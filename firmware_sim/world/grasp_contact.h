// The finger-wire contact of the grasp model (grasp_model.h): the anchor's loads, the closing
// stroke in the hinge plane and the seating of the wire between the fingers. Shared by
// grasp_model.cc and grasp_contact.cc only; not part of the grasp model's interface.
#pragma once

#include <optional>

#include "core/frames.h"
#include "firmware_sim/world/grasp_model.h"
#include "firmware_sim/world/needle.h"

namespace needlepick::sim_world::grasp_contact {

// Penetrations below this count as touching. Unit: m.
inline constexpr double kTouch_m = 1e-9;

// Loads on the anchor when the needle is at X_TN instead of X_TN_rest.
struct AnchorLoad {
  double force_n = 0.0;
  double torque_nm = 0.0;
  Vector3 displacement_T = Vector3::Zero();
  double rotation_rad = 0.0;
};

// Outcome of the closing stroke in the hinge plane.
struct Closing {
  bool between = false;  // the wire was between the fingers' faces
  bool trapped = false;  // seated at rho_seat
  bool squeezed_out = false;
  double rho_seat_m = 0.0;  // distance from the hinge along the closing plane
};

AnchorLoad anchor_load(const NeedleAnchor& anchor, const Pose& X_TN_rest, const Pose& X_TN);

// The closing stroke in the hinge plane: wire centre c0 = (y, rho = z + length) at rest, the
// fingers closing from the half-angle `half0`; K is the spring of the anchor at the wire point
// (force on the wire -K * displacement), absent for a free needle.
Closing simulate_closing(const Eigen::Vector2d& c0, double half0, double r, double mu,
                         double length, const std::optional<Eigen::Matrix2d>& K);

// The anchor's compliance at the wire point p (in T) restricted to the hinge plane (y, z), as a
// stiffness.
Eigen::Matrix2d hinge_plane_stiffness(const NeedleAnchor& anchor, const Vector3& lever_T);

// Least-energy rigid motion of the needle about the anchor (free: about the wire point) that puts
// the wire point at s into the closing plane at z_T = z_seat with its tangent in the plane.
// Returns nullopt when it does not converge (a wire square to the closing plane).
std::optional<Pose> seat_needle(const Needle& needle, const Pose& X_TN, double s, double z_seat,
                                const std::optional<NeedleAnchor>& anchor);

}  // namespace needlepick::sim_world::grasp_contact
