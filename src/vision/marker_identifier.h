// Names candidate stereo pairs as the needle's markers: from the model's inter-marker distances
// (the unequal gaps tell tip from tail), and, for two or one visible markers, from continuity
// with their last triangulated positions (the identity memory). Also remembers the last frame
// that saw all three markers, from which lost markers are re-acquired (reacquisition.h).
#pragma once

#include <array>
#include <vector>

#include "core/time.h"
#include "vision/marker_tracker_config.h"
#include "vision/needle_model.h"
#include "vision/stereo_matcher.h"

namespace needlepick {

class MarkerIdentifier {
 public:
  /// Keeps a reference to `model`, which must outlive the identifier. Uses
  /// distance_tolerance_m, identity_memory_s and identity_memory_gate_m.
  MarkerIdentifier(const NeedleModel& model, const MarkerTrackerConfig& config);

  /// Forgets every memory.
  void reset();

  /// The best naming of `pairs` at `stamp`: the triple whose three distances match the
  /// model's; else the pair whose distance matches and whose positions agree with recent
  /// memories; else one pair clearly nearest one recent memory; else nothing. Only the blob
  /// indices of the result are set.
  MarkerAssignment identify(const std::vector<PairCandidate>& pairs, Timestamp stamp) const;

  /// Marker `m` was triangulated at `p_E` (frame E, m) at `stamp`.
  void remember(std::size_t m, const Vector3& p_E, Timestamp stamp);
  /// All three markers were triangulated in one frame, at `p_E` (indexed by MarkerId).
  void remember_triple(const std::array<Vector3, kMarkerCount>& p_E);

  /// Marker `m` was triangulated no longer than identity_memory_s before `stamp`.
  bool recent(std::size_t m, Timestamp stamp) const;
  /// Some marker is recent().
  bool any_recent(Timestamp stamp) const;
  bool has_triple() const { return have_triple_; }
  /// The markers of the last frame where all three were triangulated. Unit: m, frame E.
  const std::array<Vector3, kMarkerCount>& triple_E() const { return triple_E_; }

  /// Model distance between markers `a` and `b` (MarkerId indices). Unit: m.
  double model_distance_m(std::size_t a, std::size_t b) const;

 private:
  struct Memory {
    bool valid = false;
    Vector3 p_E = Vector3::Zero();
    Timestamp stamp{0};
  };

  /// Each returns false (and leaves `best` alone) when it names nothing.
  bool name_triple(const std::vector<PairCandidate>& pairs, MarkerAssignment& best) const;
  bool name_two(const std::vector<PairCandidate>& pairs, Timestamp stamp,
                MarkerAssignment& best) const;
  bool name_one(const std::vector<PairCandidate>& pairs, Timestamp stamp,
                MarkerAssignment& best) const;

  const NeedleModel& model_;
  double distance_tolerance_m_;
  double memory_s_;
  double memory_gate_m_;
  std::array<Memory, kMarkerCount> memory_{};
  bool have_triple_ = false;
  std::array<Vector3, kMarkerCount> triple_E_{};
};

}  // namespace needlepick
