// How the assistant moves the needle it holds: scripted motion of the needle pose
// X_WN, deterministic from a seed. The assistant's grasper follows the needle rigidly (see
// Scene), so the script is written in terms of the needle.
//
// Scripts:
//   hold       the nominal pose forever;
//   waypoints  from the nominal pose, moves to random poses inside a box of W with minimum-jerk
//              transitions at a configured average speed, holding each for a random time; every
//              pose is the nominal orientation ("roughly facing the camera", as in the paper)
//              perturbed by a random in-plane rotation and a random tilt within bounds;
//   keyframes  minimum-jerk transitions between explicit timed poses, holding the first before
//              and the last after them.
// Tremor (band-limited noise, a sum of sinusoids) can be added on top of any script.
// `sample(t)` is a pure function of (config, seed, t): querying times in any order, or skipping
// times, gives the same poses, so lock-step runs are reproducible.
#pragma once

#include <cstdint>
#include <optional>
#include <random>
#include <vector>

#include "core/frames.h"
#include "core/time.h"

namespace needlepick::sim_world {

enum class MotionScript { kHold, kWaypoints, kKeyframes };

struct TremorConfig {
  /// Adds tremor on top of the script. Default true.
  bool enabled = true;
  /// Peak displacement of the tremor along each W axis (the tremor never exceeds it).
  /// Unit: m. Default 0.0002.
  double amplitude_m = 0.0002;
  /// Frequency band of the sinusoids (physiological tremor is 4-12 Hz). Unit: Hz.
  /// Defaults 4 and 12.
  double min_frequency_hz = 4.0;
  double max_frequency_hz = 12.0;
  /// Sinusoids per axis. Default 4.
  int components = 4;
};

struct WaypointConfig {
  /// Box of W inside which the needle origin (the circle centre) is placed.
  /// Unit: m. Defaults (0.03, 0.03, 0.02) .. (0.07, 0.07, 0.05).
  Vector3 box_min_W{0.03, 0.03, 0.02};
  Vector3 box_max_W{0.07, 0.07, 0.05};
  /// Average translational speed of a transition (the minimum-jerk peak is 1.875 times this).
  /// Unit: m/s. Default 0.02.
  double speed_m_s = 0.02;
  /// Average angular speed of a transition. Unit: rad/s. Default 0.5.
  double angular_speed_rad_s = 0.5;
  /// Shortest transition. Unit: s. Default 0.5.
  double min_move_s = 0.5;
  /// Each waypoint is held for a uniformly random time in [hold_min_s, hold_max_s].
  /// Unit: s. Defaults 2 and 6.
  double hold_min_s = 2.0;
  double hold_max_s = 6.0;
  /// When set (min >= 0), the first waypoint is held for a uniformly random time in
  /// [first_hold_min_s, first_hold_max_s] instead (the evaluation's `needle_moves` fault: the
  /// assistant moves the needle again soon after it came to rest). Unit: s. Default unset (-1).
  double first_hold_min_s = -1.0;
  double first_hold_max_s = -1.0;
  /// Time at the nominal pose before the first transition. Unit: s. Default 1.
  double initial_hold_s = 1.0;
  /// Bound of the random tilt of the needle plane away from the nominal one. Unit: rad.
  /// Default 20 deg.
  double max_tilt_rad = 0.3490658503988659;
  /// Bound of the random rotation about the needle normal. Unit: rad. Default 30 deg.
  double max_in_plane_rad = 0.5235987755982988;
};

/// An explicit pose of the keyframe script.
struct Keyframe {
  /// When the needle is at this pose. Unit: s, from the start of the simulation.
  double t_s = 0.0;
  /// Position of the needle origin in W. Unit: m.
  Vector3 p_W = Vector3::Zero();
  /// Rotation vector (axis * angle, expressed in N) applied to the nominal orientation:
  /// R_WN = R_WN_nominal * Exp(rotation_N). Unit: rad. Default zero.
  Vector3 rotation_N = Vector3::Zero();
};

struct AssistantMotionConfig {
  /// Default kWaypoints.
  MotionScript script = MotionScript::kWaypoints;
  /// Nominal position of the needle origin in W. Unit: m. Default (0.05, 0.05, 0.035).
  Vector3 p_W_nominal{0.05, 0.05, 0.035};
  /// Nominal orientation; when absent the needle faces the camera (see `facing_rotation`).
  std::optional<Rotation> R_WN_nominal;
  /// Rotation about the needle normal applied to the facing orientation. Unit: rad. Default 0.
  double in_plane_rad = 0.0;
  WaypointConfig waypoints;
  /// Keyframe script, strictly increasing in time; at least one when script is kKeyframes.
  std::vector<Keyframe> keyframes;
  TremorConfig tremor;
};

/// Throws std::invalid_argument for an invalid config (empty box, negative durations, unsorted
/// keyframes, ...).
void validate(const AssistantMotionConfig& config);

/// The orientation of a needle at p_W that faces the camera E: z_N points from the needle to
/// the camera, x_N (towards the middle of the arc) is W's "up" (z_W) projected onto the needle
/// plane, so the arc bows upwards; then rotated by `in_plane_rad` about z_N.
Rotation facing_rotation(const Vector3& p_W, const Pose& X_WE, double in_plane_rad = 0.0);

/// Minimum-jerk profile s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on tau in [0, 1] (clamped), and its
/// first and second derivatives with respect to tau.
double min_jerk(double tau);
double min_jerk_rate(double tau);
double min_jerk_acceleration(double tau);

/// Band-limited tremor: per W axis a sum of sinusoids with random frequencies in the band,
/// random phases and amplitudes summing to the configured peak.
class Tremor {
 public:
  Tremor(const TremorConfig& config, std::uint64_t seed);
  /// Displacement at time t (zero when disabled). Unit: m, in W.
  Vector3 offset(double t_s) const;
  /// Its time derivative. Unit: m/s, in W.
  Vector3 velocity(double t_s) const;

 private:
  struct Component {
    int axis = 0;
    double amplitude_m = 0.0;
    double omega_rad_s = 0.0;
    double phase_rad = 0.0;
  };
  std::vector<Component> components_;
};

/// The assistant's needle motion at one instant.
struct MotionSample {
  /// Pose of the needle commanded by the assistant, tremor included.
  Pose X_WN = Pose::Identity();
  /// Velocity of N's origin (tremor included) and angular velocity, both in W. Units: m/s, rad/s.
  Vector3 v_W = Vector3::Zero();
  Vector3 w_W = Vector3::Zero();
  /// True during a scripted transition; false while the script holds (tremor does not count),
  /// which is the evaluation's ground truth for "the needle is still".
  bool moving = false;
};

class AssistantMotion {
 public:
  /// A piece of the schedule: a minimum-jerk transition (or a hold when from == to).
  struct Segment {
    double t_begin_s = 0.0;
    double t_end_s = 0.0;  // +infinity for a final hold
    Pose X_WN_from = Pose::Identity();
    Pose X_WN_to = Pose::Identity();
    bool moving = false;
  };

  /// `X_WE` is the camera the nominal orientation faces. Throws std::invalid_argument for an
  /// invalid config.
  AssistantMotion(AssistantMotionConfig config, const Pose& X_WE, std::uint64_t seed);

  /// The needle pose at time t (times before 0 count as 0). Not const because the waypoint
  /// schedule is generated lazily, but the result depends only on (config, seed, t).
  MotionSample sample(Timestamp t);

  const AssistantMotionConfig& config() const { return config_; }
  const Pose& X_WN_nominal() const { return X_WN_nominal_; }
  /// The schedule generated so far (it covers every time sampled so far).
  const std::vector<Segment>& segments() const { return segments_; }

 private:
  void extend_to(double t_s);
  Pose random_waypoint();
  double uniform(double lo, double hi);
  void append(const Pose& to, double duration_s, bool moving);

  AssistantMotionConfig config_;
  Pose X_WN_nominal_ = Pose::Identity();
  Tremor tremor_;
  std::mt19937_64 rng_;
  std::vector<Segment> segments_;
  int transitions_ = 0;
};

}  // namespace needlepick::sim_world
