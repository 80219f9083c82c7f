#include "firmware_sim/world/scene.h"

#include <cmath>
#include <utility>

namespace needlepick::sim_world {
namespace {

// Below this speed a needle not held by the assistant counts as still (numerical noise of a
// rigidly held needle is far below it; a deliberate motion far above it).
constexpr double kStillSpeed_m_s = 1e-4;

// The grasper holding the needle at `s` (see AssistantGrasperConfig for the frame G).
Pose grasper_in_needle(const Needle& needle, const AssistantGrasperConfig& c) {
  const double s = c.hold_fraction * needle.arc_length();
  const Vector3 t = needle.tangent(s);
  const Vector3 n = needle.normal(s);
  const Vector3 b = Vector3::UnitZ();
  const Vector3 z = std::cos(c.approach_elevation_rad) * (std::cos(c.approach_azimuth_rad) * n +
                                                          std::sin(c.approach_azimuth_rad) * t) +
                    std::sin(c.approach_elevation_rad) * b;
  // The held wire runs across the jaws; when the jaws are not square to the wire, x_G is the
  // wire direction projected across them.
  Vector3 x = t - t.dot(z) * z;
  if (x.norm() < 1e-9) x = b - b.dot(z) * z;
  x.normalize();
  Pose X_NG = Pose::Identity();
  X_NG.linear().col(0) = x;
  X_NG.linear().col(1) = z.cross(x);
  X_NG.linear().col(2) = z;
  // The wire sits in the middle of the jaws, so the tip is half a jaw beyond it.
  X_NG.translation() = needle.point(s) + 0.5 * c.jaw_length_m * z;
  return X_NG;
}

}  // namespace

InstrumentState instrument_state(const PsmModel& model, const JointPositions& q,
                                 double jaw_angle_rad) {
  InstrumentState s;
  s.X_RT = model.forward_tool_tip(q);
  // frames() lists DH frames 1..6 then K; frame 5 (index 4) sits on the wrist-pitch axis where
  // the shaft ends.
  s.p_R_wrist = model.frames(q)[4].translation();
  s.jaw_angle_rad = jaw_angle_rad;
  return s;
}

std::string_view needle_holder_slug(NeedleHolder holder) {
  switch (holder) {
    case NeedleHolder::kAssistant:
      return "assistant";
    case NeedleHolder::kInstrument:
      return "instrument";
    case NeedleHolder::kNone:
      return "none";
  }
  return "none";
}

Scene::Scene(SceneConfig config, std::uint64_t seed)
    : config_((validate(config), std::move(config))),
      needle_(config_.needle),
      workspace_(config_.workspace),
      motion_(config_.assistant, config_.camera.X_WE, seed),
      grasp_(needle_, config_.instrument.jaw),
      X_GN_(grasper_in_needle(needle_, config_.grasper).inverse()) {
  grasp_.set_anchor(needle_anchor(config_.grasper, needle_));
  // Valid queries before the first step: the scene at t = 0, instrument parked at the RCM.
  const MotionSample start = motion_.sample(Timestamp{0});
  X_WN_ = start.X_WN;
  X_WG_ = X_WN_ * X_GN_.inverse();
  needle_still_ = !start.moving;
}

Pose Scene::X_EF() const {
  Pose X = Pose::Identity();
  X.translation() = Vector3(config_.camera.stereo_baseline_m, 0.0, 0.0);
  return X;
}

void Scene::set_instrument(const InstrumentState& state) { instrument_ = state; }

std::optional<GraspEvent> Scene::step(Timestamp now) {
  if (stepped_ && now < now_) return std::nullopt;
  const double dt = stepped_ ? to_seconds(now - now_) : 0.0;
  const Vector3 p_W_before = X_WN_.translation();
  stepped_ = true;
  now_ = now;

  const MotionSample sample = motion_.sample(now);
  const Pose X_WT_now = X_WT();
  // Where the needle would be without the instrument's fingers: with its holder.
  Pose X_WN_held = X_WN_;
  if (holder_ == NeedleHolder::kAssistant) {
    X_WN_held = sample.X_WN;
    X_WG_ = sample.X_WN * X_GN_.inverse();
  } else if (holder_ == NeedleHolder::kInstrument) {
    X_WN_held = X_WT_now * grasp_.X_TN();
  }

  std::optional<GraspEvent> event =
      grasp_.update(now, X_WT_now, instrument_.jaw_angle_rad, X_WN_held);
  // Fingers touching a needle they do not hold push it (the contact model; identity otherwise).
  X_WN_ = holder_ == NeedleHolder::kInstrument ? X_WN_held : grasp_.X_WN();
  if (event) {
    if (event->type == GraspEventType::kGrasped &&
        (holder_ != NeedleHolder::kAssistant || config_.grasper.releases_on_psm_grasp)) {
      // The needle is held where the jaws seated it (the ideal model: where it was).
      holder_ = NeedleHolder::kInstrument;
      X_WN_ = X_WT_now * grasp_.X_TN();
      grasp_.set_anchor(std::nullopt);
    } else if (event->type == GraspEventType::kGrasped) {
      // The assistant keeps the needle: it stays with the assistant's grasp.
      X_WN_ = X_WN_held;
    } else if (event->type == GraspEventType::kReleased && holder_ == NeedleHolder::kInstrument) {
      // Nothing else holds it: it stays where it was let go (no gravity in this model).
      holder_ = NeedleHolder::kNone;
    }
    events_.push_back(*event);
  }

  if (holder_ == NeedleHolder::kAssistant) {
    v_W_needle_ = sample.v_W;
    needle_still_ = !sample.moving;
  } else {
    v_W_needle_ = dt > 0.0 ? Vector3((X_WN_.translation() - p_W_before) / dt) : Vector3::Zero();
    needle_still_ = v_W_needle_.norm() < kStillSpeed_m_s;
  }
  return event;
}

std::array<Vector3, kMarkerCount> Scene::marker_centres_W() const {
  return needle_.marker_centres(X_WN_);
}

std::array<Vector3, kMarkerCount> Scene::marker_centres_R() const {
  return needle_.marker_centres(X_RN());
}

std::array<Vector3, kMarkerCount> Scene::marker_centres_E() const {
  return needle_.marker_centres(X_EN());
}

SceneSnapshot Scene::snapshot() const {
  SceneSnapshot s;
  s.stamp = now_;
  s.holder = holder_;
  s.X_WN = X_WN_;
  s.X_RN = X_RN();
  s.X_EN = X_EN();
  s.p_W_markers = marker_centres_W();
  s.p_R_markers = marker_centres_R();
  s.p_E_markers = marker_centres_E();
  s.v_W_needle = v_W_needle_;
  s.needle_still = needle_still_;
  s.X_WG = X_WG_;
  s.assistant_holds_needle = assistant_holds_needle();
  const Pose X_WR = X_RW().inverse();
  s.X_WT = X_WR * instrument_.X_RT;
  s.p_W_wrist = X_WR * instrument_.p_R_wrist;
  s.p_W_rcm = X_WR.translation();
  s.jaw_angle_rad = instrument_.jaw_angle_rad;
  return s;
}

}  // namespace needlepick::sim_world
