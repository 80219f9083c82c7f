// Configuration of the simulated scene: workspace boards, where the robot and the
// endoscope are, the needle, the assistant's grasper and its motion, the instrument's jaws and
// the thresholds that judge a grasp. Loaded from config/sim/scene.json
// ("$schema": "../schemas/scene.schema.json", "version": 1) or from a "scene" section embedded
// in another file.
//
// The defaults reproduce the paper's set-up (Table I): the needle about 150 mm below the RCM
// (z_R ~ -0.15 m, reachable with an insertion of about 0.15 m), the left camera about 80 mm from
// the needle looking down into the corner of the boards, a 5.5 mm stereo baseline.
//
// Poses in the file are objects with "translation_m" plus one of "rpy_deg" (R = Rz(yaw) *
// Ry(pitch) * Rx(roll), values [roll, pitch, yaw]) or "rotation" (9 numbers, row-major); camera
// poses may instead be given as {"position_m", "look_at_m", "up"}.
#pragma once

#include <cstdint>
#include <filesystem>

#include "core/config.h"
#include "core/frames.h"
#include "firmware_sim/world/assistant_motion.h"
#include "firmware_sim/world/grasp_model.h"
#include "firmware_sim/world/grasp_outcome.h"
#include "firmware_sim/world/needle.h"
#include "firmware_sim/world/workspace.h"

namespace needlepick::sim_world {

/// Pose of a camera at p_W_eye looking at p_W_target, in the OpenCV convention (z towards the
/// target, x to the right of the image, y down), with `up_W` appearing up in the image.
Pose look_at(const Vector3& p_W_eye, const Vector3& p_W_target, const Vector3& up_W);

/// R = Rz(rpy.z) * Ry(rpy.y) * Rx(rpy.x), i.e. roll about x, then pitch about y, then yaw about z,
/// all about fixed axes. Unit: rad.
Rotation rotation_from_rpy(const Vector3& rpy_rad);

/// Default X_RW: W rotated 30 deg about z_R, placed so that the nominal needle centre
/// (0.05, 0.05, 0.035) in W is at (-0.005, 0.005, -0.150) in R.
Pose default_X_RW();
/// Default X_WE: the left camera at (0.0992, 0.0992, 0.0744) in W looking at the nominal needle
/// centre (0.05, 0.05, 0.035), about 80 mm away, with z_W up in the image.
Pose default_X_WE();

struct CameraConfig {
  /// Left camera E in W. Default `default_X_WE()`.
  Pose X_WE = default_X_WE();
  /// The right camera F is this far along +x_E, with E's orientation. Unit: m. Default 0.0055.
  double stereo_baseline_m = 0.0055;
};

/// The assistant's laparoscopic grasper holding the needle. Grasper frame G: origin at the tip of
/// its closed jaws, z_G along the jaws (from the port towards the tip), x_G across the jaws along
/// the held wire, y_G = z_G x x_G. The held wire point lies in the middle of the jaws; the shaft
/// is a cylinder from the jaw hinge (jaw_length behind the tip) back along -z_G.
struct AssistantGrasperConfig {
  /// Where it holds the needle, as a fraction of the arc from the tip. Default 0.25: between the
  /// tip and middle marker bands, clear of every band and of the planned grasp point (2/3).
  double hold_fraction = 0.25;
  /// Direction of the jaws (z_G) in the Frenet frame (t, n, b = z_N) of the held point:
  /// z_G = cos(el) * (cos(az) * n + sin(az) * t) + sin(el) * b. The default elevation brings the
  /// shaft from outside the circle and from the side z_N points to (the camera's).
  /// Units: rad. Defaults azimuth 0, elevation -40 deg.
  double approach_azimuth_rad = 0.0;
  double approach_elevation_rad = -0.6981317007977318;
  /// Jaw length and width. Unit: m. Defaults 0.012 and 0.002.
  double jaw_length_m = 0.012;
  double jaw_width_m = 0.002;
  /// Shaft radius and the length drawn. Unit: m. Defaults 0.0025 (a 5 mm instrument) and 0.08.
  double shaft_radius_m = 0.0025;
  double shaft_length_m = 0.08;
  /// The grasp as a spring about the held point, for the contact model (see NeedleAnchor).
  /// Translational stiffness: the endpoint stiffness of the human arm holding a posture is of
  /// the order of several hundred N/m (Mussa-Ivaldi, Hogan & Bizzi, J. Neurosci. 5(10), 1985);
  /// through the port the tip of a laparoscopic instrument held about its middle sees the
  /// same. Unit: N/m. Default 500.
  double translational_stiffness_n_per_m = 500.0;
  /// Rotational stiffness about the held point: the needle pivots in the grasper's jaws against
  /// the friction torque mu * grip * jaw_width / 2 (1.5 mN*m with the defaults); 0.03 N*m/rad is
  /// that torque spent over a 1 mm seating displacement at a 10 mm lever (the PSM's grasp point
  /// is about 10 mm from the assistant's), as the equivalent quadratic spring (physically
  /// argued, no published figure). Unit: N*m/rad. Default 0.03.
  double rotational_stiffness_nm_per_rad = 0.03;
  /// Pinch force of the grasper on the needle: 6.8 N, the mean pinch force laparoscopic users
  /// applied (Heijnsdijk et al., Surg. Endosc. 18, 2004, 980-985). Unit: N. Default 6.8.
  double grip_force_n = 6.8;
  /// Static friction of the needle in the grasper's jaws (as JawConfig::friction_coefficient).
  /// The grasp slips at the force 2 * mu * grip (both jaws) and pivots at the torque
  /// mu * grip * jaw_width / 2. Default 0.225.
  double friction_coefficient = 0.225;
  /// The grasper lets go of the needle when the PSM's jaws grasp it (hand-off). When false the
  /// assistant keeps the needle: PSM grasps are still reported but the needle does not follow
  /// the PSM. Default true.
  bool releases_on_psm_grasp = true;
};

/// The PSM instrument (Large Needle Driver) as the scene sees it.
struct InstrumentConfig {
  JawConfig jaw;
  /// Radius of the instrument shaft. Unit: m. Default 0.004 (an 8 mm instrument).
  double shaft_radius_m = 0.004;
};

struct SceneConfig {
  WorkspaceConfig workspace;
  /// Pose of the workspace W in the robot base R (the paper's ^{rc}T_{ws}). Default
  /// `default_X_RW()`.
  Pose X_RW = default_X_RW();
  CameraConfig camera;
  NeedleConfig needle;
  AssistantGrasperConfig grasper;
  AssistantMotionConfig assistant;
  InstrumentConfig instrument;
  OutcomeThresholds outcome;
};

/// Throws std::invalid_argument when any part is invalid (used for configs built in code).
void validate(const SceneConfig& config);

/// The assistant's grasp of `grasper` on `needle` as the contact model's anchor.
NeedleAnchor needle_anchor(const AssistantGrasperConfig& grasper, const Needle& needle);

/// The same scene with the ideal grasp (JawConfig::contact_model false: the wire anywhere in
/// the swept wedge held rigidly where it was, no finger-wire collisions), for an `--ideal` run.
SceneConfig make_ideal(SceneConfig config);

/// Reads a scene section: every field is optional (defaults above) and unknown fields are
/// errors; finishes `section`. Throws ConfigError naming the file and the field.
SceneConfig parse_scene_config(ConfigReader& section);

/// Loads a scene file (checks "$schema" ends in scene.schema.json and "version" is 1).
SceneConfig load_scene_config(const std::filesystem::path& path);

/// The shipped simulated scene: sim/scene.json of the configuration directory `config_dir`.
std::filesystem::path default_scene_config_path(const std::filesystem::path& config_dir);

}  // namespace needlepick::sim_world
