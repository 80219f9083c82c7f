// Typed configuration of the simulated dVRK arm and its safety judge: the "arm" and "judge"
// sections of config/firmware_sim.json (schema config/schemas/firmware_sim.schema.json). The file
// may also hold a "scene" section, which belongs to the scene model and is skipped here.
// Every value is SI (rad, m, s, kg, N, N·m) unless its name carries a unit suffix.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "core/config.h"
#include "core/frames.h"
#include "core/joints.h"
#include "kinematics/psm_kinematics_config.h"

namespace needlepick::sim_arm {

/// Axes of the simulated arm: the six PSM joints in dVRK order, then the jaw.
inline constexpr int kArmAxisCount = kPsmJointCount + 1;
inline constexpr int kJawAxis = kPsmJointCount;
using AxisVector = Eigen::Matrix<double, kArmAxisCount, 1>;

/// dVRK names of the axes, as in sawIntuitiveResearchKit's PSM configuration.
inline constexpr std::array<std::string_view, kArmAxisCount> kAxisNames{
    "yaw", "pitch", "insertion", "roll", "wrist_pitch", "wrist_yaw", "jaw"};

/// Dynamics, PID, sensing and motion limits of one axis. Units: rad, rad/s, N·m, kg·m² for the
/// revolute axes; m, m/s, N, kg for the insertion.
///
/// The plant is J·q̈ = u − b·q̇ − f_c·sgn(q̇) (Karnopp stick-slip: at rest it sticks while |u| ≤
/// f_c), integrated in `plant_substeps` per PID tick with u held. The PID is dVRK's:
/// u = sat(Kp·(q_sp − q_meas) + Kd·(q̇_sp − q̇_meas)). J is chosen for each axis so that the dVRK
/// gains give a damping ratio ζ = (Kd + b) / (2·√(Kp·J)) of about 1 (no overshoot to speak of)
/// and a natural frequency ω = √(Kp/J) of 39–133 rad/s, far below the Nyquist limit of
/// the 1500 Hz loop (ω·Δt ≤ 0.09).
struct AxisConfig {
  /// PID proportional gain. N·m/rad (N/m). Defaults (dVRK): yaw 120, pitch 120, insertion 6000,
  /// roll/wrist/jaw 6.
  double p_gain = 120.0;
  /// PID derivative gain. N·m·s/rad (N·s/m). Defaults (dVRK): yaw 6, pitch 5, insertion 200,
  /// roll/wrist/jaw 0.09.
  double d_gain = 6.0;
  /// Reflected inertia. kg·m² (kg). Defaults: yaw 0.08 (ζ 0.98, ω 39 rad/s), pitch 0.055
  /// (ζ 0.98, ω 47 rad/s), insertion 1.8 (ζ 0.99, ω 58 rad/s), roll/wrist/jaw 3.4e-4 (ζ 1.0,
  /// ω 133 rad/s).
  double inertia = 0.08;
  /// Viscous friction b. N·m·s/rad (N·s/m). Defaults: yaw/pitch 0.05, insertion 5,
  /// roll/wrist/jaw 1e-3.
  double viscous_friction = 0.05;
  /// Coulomb friction f_c; it bounds the steady-state error by f_c/Kp. N·m (N). Defaults:
  /// yaw/pitch 0.02, insertion 0.3, roll/wrist/jaw 2e-4.
  double coulomb_friction = 0.02;
  /// Effort saturation of the amplifier. N·m (N). Defaults: yaw/pitch 4, insertion 40,
  /// roll/wrist/jaw 0.3.
  double effort_limit = 4.0;
  /// PID tracking-error tolerance: |q_sp − q_meas| above it turns the PID off and faults.
  /// rad (m). Defaults (dVRK): yaw/pitch 0.5, insertion 0.05, roll/wrist/jaw 0.6.
  double tracking_tolerance = 0.5;
  /// Encoder resolution: measured positions are multiples of it. rad (m). Defaults: yaw/pitch
  /// 1e-5, insertion 1e-6, roll/wrist/jaw 5e-5.
  double encoder_resolution = 1e-5;
  /// Standard deviation of the white noise added before quantisation. rad (m). Defaults:
  /// yaw/pitch 5e-6, insertion 5e-7, roll/wrist/jaw 2e-5.
  double position_noise = 5e-6;
  /// Standard deviation of the noise on the measured velocity, which stands in for the FPGA's
  /// encoder-period velocity estimate. rad/s (m/s). Defaults: yaw/pitch 1e-4, insertion 1e-5,
  /// roll/wrist/jaw 5e-4.
  double velocity_noise = 1e-4;
  /// move_jp velocity limit. rad/s (m/s). Defaults (dVRK): yaw/pitch 90°/s, insertion 0.2,
  /// roll/wrist/jaw 1080°/s.
  double move_velocity_limit = 1.5707963267948966;
  /// move_jp acceleration limit. rad/s² (m/s²). Defaults (dVRK): yaw/pitch 90°/s², insertion
  /// 0.2, roll/wrist/jaw 720°/s².
  double move_acceleration_limit = 1.5707963267948966;
};

/// The default AxisConfig of each axis (index as kAxisNames).
AxisConfig default_axis_config(int axis);

/// The systematic error of one cable-driven PSM: what separates the true link positions from
/// the encoder readings on a real dVRK, and what the nominal model then gets wrong. A given arm
/// has ONE such error: every random part is drawn from `arm_seed`, never from a trial's seed, so
/// that every trial, the calibration and the accuracy check meet the same arm (trial noise such
/// as the encoders' stays per trial). The models act in this order on the motor-side (encoder)
/// position q_m of each joint, none of them seen by measured_js:
///   1. backlash: q_b = P_w(q_m), a play operator of width w per joint (direction-dependent);
///   2. cable stretch: q_s = q_b + c·(τ_g(q) − u), c the cable compliance, τ_g the gravity load
///      the cable carries, u the PID effort (the link lags the motor by effort / stiffness);
///   3. offsets: q_t = q_s + o (homing offsets; the insertion offset, from the potentiometers,
///      deforms the workspace spherically about the RCM) and q_t,ins += s·q_s,ins (scale);
///   4. jaw coupling: q_t,wrist_pitch += k_p·jaw, q_t,wrist_yaw += k_y·jaw (the EndoWrist's
///      coupled jaw/wrist cables).
/// docs/simulator.md ("Arm error model") gives the source of every default magnitude.
struct ArmErrorConfig {
  /// Seed of this arm's systematic error (offsets, scale and coupling are drawn from it).
  /// Default 1.
  int arm_seed = 1;

  /// Homing offsets and insertion scale: q_t = q + o with o_i ~ N(0, std_dev_i), and
  /// q_t,ins += s·q_ins with s ~ N(0, insertion_scale_std). The dVRK homes its relative
  /// encoders from potentiometers (sawIntuitiveResearchKit wiki, "Debugging Potentiometer
  /// Issues"), so the offsets belong to the arm; with the other models they give errors of
  /// the order Hwang et al. (RA-L 2020) measure on an uncalibrated dVRK (2.96 mm mean).
  struct JointOffsets {
    /// Default true.
    bool enabled = true;
    /// σ of each joint's offset. rad (m for the insertion, index 2). Default
    /// [0.003, 0.003, 0.001, 0.005, 0.005, 0.005].
    std::array<double, kPsmJointCount> std_dev{0.003, 0.003, 0.001, 0.005, 0.005, 0.005};
    /// σ of the relative insertion scale error. Default 0.005.
    double insertion_scale_std = 0.005;
  } joint_offsets;

  /// Direction-dependent play of each cable-driven joint: the link follows the motor only
  /// after the motor has taken up the slack; the loop width (output for the same input from
  /// either side) is the width. Defaults: yaw 7.5e-3 rad, pitch 8.7e-3 rad, insertion 4.9e-4 m:
  /// the RAVEN-II joint error left after fixed-offset compensation, 0.43°, 0.50°, 0.49 mm
  /// (Peng et al., "Efficient Data-driven Joint-level Calibration of Cable-driven Surgical
  /// Robots", arXiv:2408.01604, 2024: a learned model removes 76 % of it, leaving 0.104°,
  /// 0.120°, 0.118 mm). Roll/wrist pitch/wrist yaw 0.0175 rad (1°): the low end of the few
  /// degrees of cable-driven wrist error on the dVRK (Hwang et al., "Efficiently Calibrating
  /// Cable-Driven Surgical Robots With RGBD Fiducial Sensing and Recurrent Neural Networks",
  /// IEEE RA-L 2020).
  struct Backlash {
    /// Default true.
    bool enabled = true;
    /// Play width per joint. rad (m for the insertion).
    std::array<double, kPsmJointCount> width{7.5e-3, 8.7e-3, 4.9e-4, 0.0175, 0.0175, 0.0175};
  } backlash;

  /// Cable stretch of the outer joints (yaw, pitch, insertion) under load. The gravity load of
  /// joint i is gravity_load_i · (ĝ · u_i), u_i the unit direction in which joint i moves the
  /// wrist point, ĝ = gravity_R.
  struct CableStretch {
    /// Default true.
    bool enabled = true;
    /// Compliance of the cable drive (1 / stiffness). rad/(N·m) for yaw and pitch, m/N for the
    /// insertion. Default [8.7e-3, 8.7e-3, 5.1e-5]: 0.25° and 0.25 mm of sag under the
    /// default gravity loads, half of Peng et al. 2024's load- and direction-dependent joint
    /// error (the backlash above takes the other half). Cable slack and stretch give RAVEN-II
    /// end-effector errors up to 10 mm (Peng et al., "Real-time Data Driven Precision Estimator
    /// for RAVEN-II Surgical Robot End Effector Position", ICRA 2020).
    std::array<double, 3> compliance{8.7e-3, 8.7e-3, 5.1e-5};
    /// Gravity load the cable carries when joint i's direction of motion is vertical. N·m for
    /// yaw and pitch, N for the insertion. Default [0.5, 0.5, 4.9] (about 0.5 kg of instrument
    /// and carriage, 0.1 m from the RCM): an order-of-magnitude estimate, not a measurement;
    /// only its product with the compliance comes from a source).
    std::array<double, 3> gravity_load{0.5, 0.5, 4.9};
    /// Direction of gravity in R (unit vector, normalised on load). Default [0, 0, -1]: the
    /// scene's X_RW keeps z_R up.
    std::array<double, 3> gravity_R{0.0, 0.0, -1.0};
  } cable_stretch;

  /// Jaw/wrist coupling: k_p ~ N(0, wrist_pitch_std), k_y ~ N(0, wrist_yaw_std). rad/rad.
  /// The EndoWrist drives both jaws and the wrist through shared cables; Hwang et al. (RA-L
  /// 2020) find the dVRK's joint errors coupled across joints.
  struct JawCoupling {
    /// Default true.
    bool enabled = true;
    /// Defaults 0.03 (1.4° of wrist error at 0.8 rad of jaw opening, within the few degrees of
    /// wrist error of Hwang et al. 2020).
    double wrist_pitch_std = 0.03;
    double wrist_yaw_std = 0.03;
  } jaw_coupling;
};

/// Scales every magnitude of the systematic error by `factor`, keeping the arm (its seed): the
/// same arm, its error `factor` times larger.
void scale_arm_error(ArmErrorConfig& error, double factor);

/// The simulated PSM: its loop rate, timing of the state machine and per-axis parameters.
struct ArmConfig {
  /// PSM kinematics file. A relative path in the file is resolved against the config file's
  /// directory; a file that names none gets the shipped one (parse_arm_config's `config_dir`).
  /// Default empty (load_arm_kinematics refuses it).
  std::filesystem::path kinematics_file;
  /// IO/PID loop rate. Hz. Default 1500 (dVRK).
  int pid_rate_hz = 1500;
  /// Plant integration steps per PID tick. Default 4.
  int plant_substeps = 4;
  /// PC↔controller watchdog: with no message for longer than this while powered, the arm powers
  /// off and faults "watchdog". s. Default 0.030 (dVRK).
  double watchdog_timeout_s = 0.030;
  /// Time from `enable` to ENABLED (amplifiers powering, brakes releasing). s. Default 0.4.
  double power_on_time_s = 0.4;
  /// Joints the arm starts at, powered off. Default all zero (tool retracted into the cannula).
  std::array<double, kPsmJointCount> initial_joints{0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
  /// Jaw angle the arm starts at. rad. Default 0.
  double initial_jaw_rad = 0.0;
  /// Goal of `home`: dVRK's zero pose with the tool 5 cm past the RCM, out of the cannula and
  /// past the 43 mm Cartesian minimum. Default [0, 0, 0.05, 0, 0, 0].
  std::array<double, kPsmJointCount> home_joints{0.0, 0.0, 0.05, 0.0, 0.0, 0.0};
  /// Jaw goal of `home`. rad. Default 0.
  double home_jaw_rad = 0.0;
  /// servo_jp velocity feed-forward is the difference of consecutive goals over their interval;
  /// goals further apart than this carry no feed-forward (a new stream or a jump). s.
  /// Default 0.02.
  double servo_feedforward_max_gap_s = 0.02;
  /// Per-axis parameters, index as kAxisNames.
  std::array<AxisConfig, kArmAxisCount> axes = default_axes();
  /// The arm's systematic error; every model is on in the shipped config.
  ArmErrorConfig error;

  static std::array<AxisConfig, kArmAxisCount> default_axes();
};

/// A forbidden half-space for the instrument tip, in frame R. The normal points out of the
/// solid (e.g. up out of a checkerboard, into the free workspace); the tip is inside the
/// forbidden half-space when n·(p − point) < 0, with penetration depth −n·(p − point).
struct ForbiddenHalfSpace {
  /// A point on the plane. m, frame R.
  Vector3 p_R_point = Vector3::Zero();
  /// Outward unit normal, frame R (normalised on load).
  Vector3 n_R_outward = Vector3::UnitZ();
  /// Optional finite extent, for a board rather than an infinite plane: the tip counts as
  /// inside only when its projection lies within [0, extent_u_m] along u_R and [0, extent_v_m]
  /// along v_R from p_R_point (unit in-plane axes, frame R). An extent of 0 is unbounded.
  /// Defaults: unbounded.
  Vector3 u_R = Vector3::UnitX();
  Vector3 v_R = Vector3::UnitY();
  double extent_u_m = 0.0;
  double extent_v_m = 0.0;

  /// True when p_R is on the forbidden side and, for a bounded plane, over its extent.
  bool contains(const Vector3& p_R) const;
};

/// What the safety judge treats as unsafe, and how much it keeps.
struct JudgeConfig {
  /// Setpoint speed limits per axis for servo_jp/jaw_servo_jp streams. rad/s (m/s). Defaults:
  /// the dVRK move limits (yaw/pitch 90°/s, insertion 0.2 m/s, roll/wrist/jaw 1080°/s).
  std::array<double, kArmAxisCount> velocity_limits{
      1.5707963267948966, 1.5707963267948966, 0.2, 18.84955592153876, 18.84955592153876,
      18.84955592153876,  18.84955592153876};
  /// Relative slack on the speed limits before a step counts. Default 0.05.
  double velocity_tolerance = 0.05;
  /// A setpoint step is judged over the time since the previous setpoint change, but over no
  /// more than this, so a jump after a long hold still counts as a jump. s. Default 0.01.
  double step_window_s = 0.01;
  /// How many events are kept with their details (all are counted). Default 32.
  int max_events = 32;
  /// Forbidden half-spaces for the tip T. Default none (the scene wires the workspace planes).
  std::vector<ForbiddenHalfSpace> workspace_planes;
};

/// The whole firmware_sim file as far as the arm is concerned.
struct FirmwareSimConfig {
  ArmConfig arm;
  JudgeConfig judge;
  /// Scene file ("scene_config", relative to the firmware_sim file) whose workspace boards the
  /// judge watches, as bounded forbidden half-spaces for the tool tip. Default: none.
  std::filesystem::path scene_file;
};

/// Parses a firmware_sim document (`file` names it in errors; relative paths resolve against
/// `base_dir`; an arm that names no kinematics gets default_psm_kinematics_path(config_dir),
/// `config_dir` being the shipped configuration). Throws ConfigError naming the file and field.
FirmwareSimConfig parse_firmware_sim_config(const nlohmann::json& doc, const std::string& file,
                                            const std::filesystem::path& base_dir,
                                            const std::filesystem::path& config_dir);
/// Switches every error model off: the perfect arm, whose true joints are its encoder readings.
void make_ideal(ArmConfig& arm);
void make_ideal(FirmwareSimConfig& config);

/// Reads and parses a firmware_sim file (relative paths resolve against its directory).
FirmwareSimConfig load_firmware_sim_config(const std::filesystem::path& path,
                                           const std::filesystem::path& config_dir);

/// The "arm" and "judge" sections on their own, for callers that read the file themselves.
ArmConfig parse_arm_config(ConfigReader& section, const std::filesystem::path& base_dir,
                           const std::filesystem::path& config_dir);
JudgeConfig parse_judge_config(ConfigReader& section);

/// The kinematics file of the arm config (set by parse_arm_config). Throws
/// std::invalid_argument when it is empty, ConfigError when the file is bad.
PsmKinematicsConfig load_arm_kinematics(const ArmConfig& arm);
/// Checks the arm's initial and home joints against the kinematic limits; throws ConfigError
/// naming `file` and the field (/arm/initial_joints/2, ...).
void check_arm_against_kinematics(const ArmConfig& arm, const PsmKinematicsConfig& kinematics,
                                  const std::string& file);

}  // namespace needlepick::sim_arm
