// Fault injection for the evaluation (`needlepick evaluate --faults LIST`): what can go
// wrong between the endoscope and perception, at the arm and in the scene, injected into a
// lock-step trial from the trial's seed (so a faulty trial is as reproducible as a clean one).
//
//   occlusion       the instrument or the assistant hides one or two markers, 2–3 times per
//                   trial for 0.2–1.0 s each (a dark shaft painted across them in both eyes);
//   marker_lost     one marker unseen for the whole trial (a dark patch over it in every frame);
//   frame_drop      20 % of the frames never arrive (independently at random);
//   freeze          the camera repeats one image for 0.5–2 s, with fresh stamps;
//   latency         2–3 spikes of 0.2–0.6 s during which frames arrive 100–300 ms late (in
//                   order: frames after a spike queue behind it);
//   desync          twice per trial for 1–3 s, the right eye runs 1–3 frames behind the left
//                   (each eye's own stamp is honest, as with two capture devices);
//   kinematic_bias  the arm's joint offsets and insertion scale error 3× the default model;
//   needle_moves    the assistant moves the needle again 0.7–1.5 s after it came to rest,
//                   i.e. while the tool approaches it.
// The camera faults act in CameraFaults, a step object between the renderer and perception; the
// others change the trial's arm and scene configuration (see lockstep_trial.cc).
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <optional>
#include <random>
#include <string>
#include <string_view>
#include <vector>

#include "core/time.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "vision/stereo_source.h"

namespace needlepick::evaluation {

enum class FaultKind {
  kNone,
  kOcclusion,
  kMarkerLost,
  kFrameDrop,
  kFreeze,
  kLatency,
  kDesync,
  kKinematicBias,
  kNeedleMoves,
};

inline constexpr std::array<FaultKind, 8> kAllFaultKinds{
    FaultKind::kOcclusion,     FaultKind::kMarkerLost, FaultKind::kFrameDrop,
    FaultKind::kFreeze,        FaultKind::kLatency,    FaultKind::kDesync,
    FaultKind::kKinematicBias, FaultKind::kNeedleMoves};

/// "occlusion", "marker_lost", … ("none" for kNone).
std::string_view fault_kind_name(FaultKind kind);
std::optional<FaultKind> fault_kind_from_name(std::string_view name);
/// "all" or a comma-separated list of names, no repeats; throws std::invalid_argument naming the
/// bad entry and listing the valid ones.
std::vector<FaultKind> parse_fault_list(std::string_view list);
/// The controller must grasp through these; through the others (marker_lost) it must hold.
bool fault_is_recoverable(FaultKind kind);

/// One scheduled episode of a camera fault, in the trial's clock.
struct FaultEpisode {
  Timestamp begin{0};
  Timestamp end{0};
  /// occlusion / marker_lost: bit i set hides marker i.
  unsigned marker_mask = 0;
  /// occlusion: direction of the painted shaft in the image. Unit: rad.
  double angle_rad = 0.0;
  /// latency: extra delivery delay. desync: the right eye's lag in frames.
  Duration delay{0};
  int lag_frames = 0;
};

/// Counters of what was injected (reported per trial).
struct CameraFaultCounters {
  std::uint64_t frames_in = 0;
  std::uint64_t delivered = 0;
  std::uint64_t dropped = 0;
  std::uint64_t frozen = 0;
  std::uint64_t delayed = 0;
  std::uint64_t desynced = 0;
  std::uint64_t occluded = 0;
};

class CameraFaults {
 public:
  /// Draws the schedule of `kind` from `seed`; episodes fall in [t_first, t_last] (the part of
  /// the trial where the task follows and approaches). Faults that are not camera faults (and
  /// kNone) pass frames straight through.
  CameraFaults(FaultKind kind, std::uint64_t seed, Timestamp t_first, Timestamp t_last,
               Duration frame_period);

  /// Takes the rendered pair captured at `frame.capture_stamp` (its images may be reused by the
  /// caller afterwards: they are copied when kept) and returns the pairs delivered by `now`, in
  /// order, oldest first (none, one, or a queue released after a latency spike).
  const std::vector<StereoFrame>& push(const StereoFrame& frame,
                                       const sim_world::RenderTruth& truth, Timestamp now);

  FaultKind kind() const { return kind_; }
  const std::vector<FaultEpisode>& episodes() const { return episodes_; }
  const CameraFaultCounters& counters() const { return counters_; }
  /// One line for the trial's events: the schedule in seconds from `t0`.
  std::string describe(Timestamp t0) const;

 private:
  const FaultEpisode* active(Timestamp t) const;
  void paint_occluders(StereoFrame& frame, const sim_world::RenderTruth& truth, unsigned mask,
                       double angle_rad) const;

  FaultKind kind_;
  std::mt19937_64 rng_;
  Duration frame_period_;
  std::vector<FaultEpisode> episodes_;
  CameraFaultCounters counters_;
  // freeze: the image repeated; desync: the right eye's recent images (newest last).
  cv::Mat frozen_left_, frozen_right_;
  const FaultEpisode* frozen_episode_ = nullptr;
  struct PastImage {
    cv::Mat image;
    Timestamp stamp{0};
    std::int64_t index = 0;
  };
  std::deque<PastImage> right_history_;
  // latency: frames waiting for their delivery time.
  struct Pending {
    StereoFrame frame;
    Timestamp due{0};
  };
  std::deque<Pending> pending_;
  Timestamp last_due_{0};
  std::vector<StereoFrame> out_;
};

}  // namespace needlepick::evaluation
