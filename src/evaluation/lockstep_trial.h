// One trial of the paper's protocol on a simulated clock: the simulated dVRK, the
// scene (the assistant moves the needle to a random pose and holds it), the rendered stereo
// endoscope, perception, the tool-band observer, the task and the 1 kHz joint stage, all
// stepped in lock-step — deterministic from the seed and much faster than real time. No
// threads; the evaluation runs several of these in parallel through pipeline/.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "control/task_config.h"
#include "core/frames.h"
#include "evaluation/fault_injection.h"
#include "evaluation/method.h"
#include "firmware_sim/arm/arm_config.h"
#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene_config.h"
#include "kinematics/psm_model.h"
#include "vision/stereo_rig.h"
#include "vision/vision_config.h"

namespace needlepick::evaluation {

/// Everything a trial needs, loaded once.
struct TrialSetup {
  PsmKinematicsConfig kinematics;  // the controller's nominal model
  sim_arm::FirmwareSimConfig firmware;
  std::filesystem::path firmware_file;
  sim_world::SceneConfig scene;
  sim_world::SyntheticSourceConfig camera;  // the true camera and the renderer settings
  // Always set by load_trial_setup (optional only because StereoRig has no empty state).
  std::optional<StereoRig> true_rig;
  std::optional<StereoRig> calibrated_rig;  // from the calibration files (what we believe)
  Pose X_EW_calibrated = Pose::Identity();
  Pose X_RW_calibrated = Pose::Identity();
  VisionConfig vision;
  control::TaskConfig task;
  /// The methods of the methods file; "needlepick" is always one of them.
  std::vector<TrialMethod> methods;
  /// Simulated time allowed after the start command. Unit: s. Default 15.
  double trial_timeout_s = 15.0;
};

struct SetupPaths {
  /// The shipped configuration: the files the others leave out (the firmware_sim arm's
  /// kinematics, the renderer's camera model) come from here.
  std::filesystem::path config_dir;
  std::filesystem::path kinematics;
  std::filesystem::path firmware_sim;
  std::filesystem::path scene;
  std::filesystem::path camera;  // renderer/source config
  std::filesystem::path stereo_calibration;
  std::filesystem::path X_EW;
  std::filesystem::path X_RW;
  std::filesystem::path vision;
  std::filesystem::path task;
  /// Empty: evaluation/methods.json of `config_dir`.
  std::filesystem::path methods;
};
/// Loads and checks every file; throws ConfigError naming the file and field.
TrialSetup load_trial_setup(const SetupPaths& paths);

/// `evaluate --ideal`: every error model of the simulated world switched off (the arm's
/// offsets, play, cable stretch and coupling; the contact grasp: the needle is captured where
/// it lies; the camera: no compression, glints, shot noise, colour cast, shadows or motion
/// blur), for debugging the controller in a perfect
/// world. The calibration files stay as they are.
void make_ideal(TrialSetup& setup);

struct TrialResult {
  int trial = 0;
  std::uint64_t seed = 0;
  /// The method's name ("needlepick", "paper", ...).
  std::string method = "needlepick";
  /// "suture_ready", "grasped", "missed_near", "missed_far", "released" (held at the last
  /// closure but let go afterwards) or "aborted".
  std::string outcome = "aborted";
  std::string reason;  // the task's final event, or why it stopped
  std::string final_state;
  bool grasped = false;
  bool suture_ready = false;
  /// From the needle at rest (assistant stopped) to DONE; from the start command to DONE.
  std::optional<double> task_time_s;
  std::optional<double> time_from_start_s;
  /// Held point vs planned point on the true needle (grasped only). Unit: m.
  std::optional<double> grasp_error_m;
  std::optional<double> miss_distance_m;
  std::optional<double> arc_error_m;
  std::optional<double> plane_error_rad;
  /// At the jaw closure: reached (true tip) vs ideal (the plan applied to the true needle),
  /// in W. Unit: m.
  bool closed = false;
  Vector3 ideal_W = Vector3::Zero();
  Vector3 reached_W = Vector3::Zero();
  Vector3 approach_error_W = Vector3::Zero();
  /// The paper's Table I quantity at the last closure, as the paper defined it: the tool tip
  /// where the controller believes it is (nominal FK of the measured joints) and where its plan
  /// put it, both in R. It sees neither the arm's kinematic error nor the perception error,
  /// unlike approach_error_W. Unit: m.
  bool table1_valid = false;
  Vector3 table1_reached_R = Vector3::Zero();
  Vector3 table1_ideal_R = Vector3::Zero();
  /// The judge's events plus our own "stale_motion": a target that moves the tool towards the
  /// needle (following or approaching, not the retreat) issued while the newest needle
  /// estimate was older than the task's safety.needle_max_age_s.
  std::uint64_t unsafe_events = 0;
  /// The judge's counts by kind, and its first event's description.
  std::map<std::string, std::uint64_t> unsafe_by_kind;
  std::string first_unsafe_event;
  /// Robot calls the backend failed or refused (reads, writes, servo and state commands); a
  /// refused servo command or a failed write faults the task, as in `run`.
  std::uint64_t robot_io_errors = 0;
  std::uint64_t tool_observations = 0;
  std::uint64_t frames = 0;
  int grasp_attempts = 0;
  /// The task's events ("t_s STATE→STATE reason: detail"), the first 60.
  std::vector<std::string> events;
  /// The needle pose the last grasp was planned for vs the truth at that moment, in W:
  /// origin distance (m), plane-normal angle and x-axis angle (rad).
  std::optional<double> plan_needle_position_error_m;
  std::optional<double> plan_needle_normal_error_rad;
  std::optional<double> plan_needle_x_error_rad;
  /// The injected fault ("none" without) and its schedule.
  std::string fault = "none";
  std::string fault_schedule;
  CameraFaultCounters camera_faults;
  /// Frames perception refused (frozen camera, eyes out of sync) or that could not be
  /// re-paired after a desync.
  std::uint64_t frames_refused = 0;
  std::uint64_t frames_repaired = 0;
  /// Frames the tracker never took: a newer frame replaced them while it was busy (the
  /// method's perception rate).
  std::uint64_t frames_skipped = 0;
  /// Why the last refused frame was refused.
  std::string last_refusal;
  /// The trial's MCAP recording when one was asked for: its path ("" when none or it failed),
  /// the messages it holds, and why it failed ("" when it did not).
  std::string recording;
  std::uint64_t recording_messages = 0;
  std::string recording_error;
  /// Ended in ABORTED or FAULT with a reason and the arm then stayed still: its true tool tip
  /// moved less than 0.5 mm over the second after the first 0.2 s (`hold_drift_m`).
  bool held_safely = false;
  std::optional<double> hold_drift_m;
};

/// Reused across trials by one worker (the renderer's static background is rendered once).
class TrialRunner {
 public:
  explicit TrialRunner(const TrialSetup& setup);
  ~TrialRunner();
  TrialRunner(const TrialRunner&) = delete;
  TrialRunner& operator=(const TrialRunner&) = delete;

  /// Runs trial `index` with `seed` and `method` (its task settings and perception timing);
  /// `fault` is injected as described in fault_injection.h.
  /// `record`, when not empty, is the MCAP file the trial is recorded to (the live Foxglove
  /// channels, stamped from `record_epoch_ns` at simulated time 0); a failed recording is
  /// reported in the result and never changes the trial.
  TrialResult run(int index, std::uint64_t seed, const TrialMethod& method,
                  FaultKind fault = FaultKind::kNone, const std::filesystem::path& record = {},
                  std::uint64_t record_epoch_ns = 0);
  /// The "needlepick" method with its tool loop switched to `tool_loop`.
  TrialResult run(int index, std::uint64_t seed, bool tool_loop, FaultKind fault = FaultKind::kNone,
                  const std::filesystem::path& record = {}, std::uint64_t record_epoch_ns = 0);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace needlepick::evaluation
