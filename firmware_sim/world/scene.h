// The simulated scene: workspace boards, endoscope, the needle held and moved by the
// assistant's grasper, the PSM instrument and the grasp/contact model between its jaws and the
// needle. A step object: whoever drives the simulation sets the instrument's TRUE pose (the arm
// model's, kinematic errors included) and steps the scene with the time; queries return ground
// truth for the renderer and the evaluation. No rendering, threads or files in here.
//
// Frames: W workspace (see workspace.h), R robot base = RCM, E left camera, F right
// camera, N needle (see needle.h), T instrument jaw tip (see grasp_model.h), G assistant's
// grasper jaw tip (see AssistantGrasperConfig).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string_view>
#include <vector>

#include "core/frames.h"
#include "core/joints.h"
#include "core/time.h"
#include "firmware_sim/world/assistant_motion.h"
#include "firmware_sim/world/grasp_model.h"
#include "firmware_sim/world/needle.h"
#include "firmware_sim/world/scene_config.h"
#include "firmware_sim/world/workspace.h"
#include "kinematics/psm_model.h"

namespace needlepick::sim_world {

/// The PSM instrument's true state, in R.
struct InstrumentState {
  /// Jaw tip T in R.
  Pose X_RT = Pose::Identity();
  /// End of the shaft: the wrist-pitch axis point (DH frame 5 origin) in R; the shaft runs from
  /// the RCM (R's origin) to here. Unit: m.
  Vector3 p_R_wrist = Vector3::Zero();
  /// Jaw opening angle. Unit: rad.
  double jaw_angle_rad = 0.0;
};

/// The instrument state for joint positions `q` of `model` (use the arm's true kinematics).
InstrumentState instrument_state(const PsmModel& model, const JointPositions& q,
                                 double jaw_angle_rad);

/// Who holds the needle.
enum class NeedleHolder { kAssistant, kInstrument, kNone };
/// "assistant", "instrument", "none".
std::string_view needle_holder_slug(NeedleHolder holder);

/// Ground truth of the scene at one instant.
struct SceneSnapshot {
  Timestamp stamp{0};
  NeedleHolder holder = NeedleHolder::kAssistant;
  /// Needle pose in W, R and E.
  Pose X_WN = Pose::Identity();
  Pose X_RN = Pose::Identity();
  Pose X_EN = Pose::Identity();
  /// Marker centres (tip, middle, tail) in W, R and E. Unit: m.
  std::array<Vector3, kMarkerCount> p_W_markers{};
  std::array<Vector3, kMarkerCount> p_R_markers{};
  std::array<Vector3, kMarkerCount> p_E_markers{};
  /// Velocity of the needle origin in W. Unit: m/s.
  Vector3 v_W_needle = Vector3::Zero();
  /// Ground truth for "the needle is still" (see Scene::needle_still).
  bool needle_still = true;
  /// Assistant's grasper jaw tip G in W, and whether it still holds the needle.
  Pose X_WG = Pose::Identity();
  bool assistant_holds_needle = true;
  /// Instrument jaw tip T, shaft end (wrist) and the RCM in W; the jaw angle (rad).
  Pose X_WT = Pose::Identity();
  Vector3 p_W_wrist = Vector3::Zero();
  Vector3 p_W_rcm = Vector3::Zero();
  double jaw_angle_rad = 0.0;
};

class Scene {
 public:
  /// Every random process of the scene derives from `seed`. Throws std::invalid_argument for an
  /// invalid config.
  Scene(SceneConfig config, std::uint64_t seed);

  /// The instrument's true state, used from the next step on.
  void set_instrument(const InstrumentState& state);
  /// Advances the scene to `now`: moves the assistant, runs the grasp model and moves the needle
  /// with whoever holds it. Returns the grasp event of this step, if any. A time earlier than
  /// the last step's is ignored (nothing changes, no event).
  std::optional<GraspEvent> step(Timestamp now);

  const SceneConfig& config() const { return config_; }
  const Needle& needle() const { return needle_; }
  const Workspace& workspace() const { return workspace_; }
  Timestamp now() const { return now_; }

  // Fixed frames.
  const Pose& X_RW() const { return config_.X_RW; }
  const Pose& X_WE() const { return config_.camera.X_WE; }
  Pose X_EF() const;
  Pose X_WF() const { return X_WE() * X_EF(); }
  Pose X_RE() const { return X_RW() * X_WE(); }
  /// The boards in W and in R (point + inward normal + extent; for the safety judge in R).
  const std::vector<WorkspacePlane>& planes_W() const { return workspace_.planes_W(); }
  std::vector<WorkspacePlane> planes_R() const { return workspace_.planes_in(X_RW()); }

  // The needle.
  NeedleHolder holder() const { return holder_; }
  const Pose& X_WN() const { return X_WN_; }
  Pose X_RN() const { return X_RW() * X_WN_; }
  Pose X_EN() const { return X_WE().inverse() * X_WN_; }
  std::array<Vector3, kMarkerCount> marker_centres_W() const;
  std::array<Vector3, kMarkerCount> marker_centres_R() const;
  std::array<Vector3, kMarkerCount> marker_centres_E() const;
  /// Velocity of the needle origin in W over the last step. Unit: m/s.
  const Vector3& v_W_needle() const { return v_W_needle_; }
  /// Ground truth for the stationarity detector: while the assistant holds the needle, true when
  /// its script is holding (tremor does not count as motion); otherwise true when the needle
  /// moved slower than 0.1 mm/s over the last step.
  bool needle_still() const { return needle_still_; }

  // The assistant's grasper.
  /// Jaw tip G of the grasper in W (frozen where it let go once it released the needle).
  const Pose& X_WG() const { return X_WG_; }
  /// The needle in the grasper frame while it holds it (fixed by the config), before any push
  /// of the instrument's fingers (the contact model displaces the needle from it elastically).
  const Pose& X_GN() const { return X_GN_; }
  bool assistant_holds_needle() const { return holder_ == NeedleHolder::kAssistant; }

  // The instrument.
  const InstrumentState& instrument() const { return instrument_; }
  Pose X_WT() const { return X_RW().inverse() * instrument_.X_RT; }
  const GraspModel& grasp_model() const { return grasp_; }
  /// Every grasp event so far, in order.
  const std::vector<GraspEvent>& grasp_events() const { return events_; }

  SceneSnapshot snapshot() const;

 private:
  SceneConfig config_;
  Needle needle_;
  Workspace workspace_;
  AssistantMotion motion_;
  GraspModel grasp_;
  Pose X_GN_ = Pose::Identity();

  Timestamp now_{0};
  bool stepped_ = false;
  NeedleHolder holder_ = NeedleHolder::kAssistant;
  Pose X_WN_ = Pose::Identity();
  Pose X_WG_ = Pose::Identity();
  Vector3 v_W_needle_ = Vector3::Zero();
  bool needle_still_ = true;
  InstrumentState instrument_;
  std::vector<GraspEvent> events_;
};

}  // namespace needlepick::sim_world
