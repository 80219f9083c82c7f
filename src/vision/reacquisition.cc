#include "vision/reacquisition.h"

#include <cmath>

namespace needlepick {
Reacquisition::Reacquisition(const StereoRig& rig, const Triangulator& triangulator, double half_px)
    : rig_(rig), triangulator_(triangulator), half_px_(half_px) {}

void Reacquisition::clear() {
  for (auto& eye_windows : windows_) eye_windows.fill(cv::Rect());
}

bool Reacquisition::plan(const EyeTracks& tracks, bool have_triple,
                         const std::array<Vector3, kMarkerCount>& triple_E, cv::Size image_size) {
  clear();
  if (!have_triple) return false;
  // Where the visible markers are now (triangulated Kalman predictions) and were in the triple.
  std::array<Vector3, kMarkerCount> now_E{};
  std::array<bool, kMarkerCount> visible{};
  std::size_t n_visible = 0;
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    const MarkerTrack& l = tracks[kLeftEye][m];
    const MarkerTrack& r = tracks[kRightEye][m];
    if (!l.alive() || !r.alive()) continue;
    const TriangulatedPoint p = triangulator_.triangulate(l.predicted_px(), r.predicted_px());
    if (!p.p_E.allFinite()) continue;
    now_E[m] = p.p_E;
    visible[m] = true;
    ++n_visible;
  }
  if (n_visible == 0) return false;
  // The smallest rigid motion taking the triple's visible markers to now: with two markers, the
  // rotation between their connecting vectors about their midpoint; with one, a translation.
  Vector3 from_centre = Vector3::Zero(), to_centre = Vector3::Zero();
  std::array<std::size_t, 2> seen{};
  std::size_t k = 0;
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    if (!visible[m]) continue;
    from_centre += triple_E[m];
    to_centre += now_E[m];
    if (k < seen.size()) seen[k] = m;
    ++k;
  }
  from_centre /= static_cast<double>(n_visible);
  to_centre /= static_cast<double>(n_visible);
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  if (n_visible >= 2) {
    const Vector3 a = triple_E[seen[1]] - triple_E[seen[0]];
    const Vector3 b = now_E[seen[1]] - now_E[seen[0]];
    if (a.norm() > 1e-6 && b.norm() > 1e-6) {
      R = Eigen::Quaterniond::FromTwoVectors(a, b).toRotationMatrix();
    }
  }
  const cv::Rect image(0, 0, image_size.width, image_size.height);
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    const bool lost = !tracks[kLeftEye][m].alive() || !tracks[kRightEye][m].alive();
    if (!lost) continue;
    const Vector3 p_E = to_centre + R * (triple_E[m] - from_centre);
    for (std::size_t e = 0; e < 2; ++e) {
      if (tracks[e][m].alive()) continue;  // still tracked in this eye: its own window is used
      const cv::Point2d c = rig_.project(e == kLeftEye ? Eye::kLeft : Eye::kRight, p_E);
      if (!std::isfinite(c.x) || !std::isfinite(c.y)) return false;
      const cv::Rect w(static_cast<int>(std::floor(c.x - half_px_)),
                       static_cast<int>(std::floor(c.y - half_px_)),
                       static_cast<int>(std::ceil(2.0 * half_px_)) + 1,
                       static_cast<int>(std::ceil(2.0 * half_px_)) + 1);
      if ((w & image).empty()) return false;  // predicted outside the image
      windows_[e][m] = w;
      centres_px_[e][m] = c;
    }
  }
  return true;
}

}  // namespace needlepick
