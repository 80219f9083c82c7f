#include "robot_io/dvrk_robot_io.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>

namespace needlepick {
namespace {

std::string missing_items_message(std::uint32_t seen) {
  std::string names;
  std::string entries;
  for (const DvrkRequiredItem& r : kDvrkRequiredItems) {
    if ((seen & bit(r.item)) != 0) continue;
    if (!names.empty()) {
      names += ", ";
      entries += ", ";
    }
    names += r.name;
    entries +=
        "{\"name\": \"" + std::string(r.name) + "\", \"type\": \"" + std::string(r.type) + "\"}";
  }
  return "the arm streamer does not send " + names + ": add to its \"read-commands\": " + entries +
         " (config/dvrk/streamer-PSM1.json)";
}

}  // namespace

DvrkRobotIo::DvrkRobotIo(DvrkRobotIoConfig cfg)
    : cfg_(std::move(cfg)),
      link_impl_(cfg_),
      servo_period_(from_seconds(1.0 / std::max(1.0, cfg_.servo_rate_hz))) {
  // Room for every message describe() builds, so that a change of problem in the control loop
  // rarely allocates (it is not the steady state either way).
  state_.link_problem.reserve(512);
  state_.operating_state.sub_state.reserve(64);
}

DvrkRobotIo::~DvrkRobotIo() {
  // Leave a real arm holding still rather than tracking our last setpoint.
  if (active_) (void)deactivate();
}

Status DvrkRobotIo::configure() {
  if (configured_) return Status::ok();
  if (Status s = link_impl_.open(); !s) return s;
  configured_ = true;
  return Status::ok();
}

Status DvrkRobotIo::activate() {
  if (!configured_) return Status{StatusCode::kUnavailable, "dvrk backend is not configured"};
  if (active_) return Status::ok();
  state_ = RobotState{};
  state_.link_problem.reserve(512);
  state_.operating_state.sub_state.reserve(64);
  link_ = LinkState{};
  // Room for the longest dVRK sub-state (CALIBRATING_ENCODERS_FROM_POTS): copying the I/O
  // thread's state into these never allocates on the control thread.
  link_.robot.operating_state.sub_state.reserve(64);
  link_.robot.link_problem.reserve(64);
  seen_update_seq_ = 0;
  seen_heard_seq_ = 0;
  last_heard_.reset();
  last_new_.reset();
  first_heard_.reset();
  talking_ = false;
  problem_ = Problem::kNone;
  described_missing_ = 0;
  queued_state_count_ = 0;
  pending_motion_.reset();
  pending_jaw_rad_.reset();
  hold_pending_ = false;
  last_servo_sent_.reset();
  link_impl_.start();
  active_ = true;
  return Status::ok();
}

Status DvrkRobotIo::deactivate() {
  if (!active_) return Status::ok();
  active_ = false;
  queued_state_count_ = 0;
  pending_motion_.reset();
  pending_jaw_rad_.reset();
  if (talking_) (void)post(LinkCommand{LinkCommand::Kind::kHold, {}, 0.0});
  link_impl_.stop();  // sends what was posted, then joins
  return Status::ok();
}

bool DvrkRobotIo::state_commands_allowed() const {
  return link_.system_heard && state_.operating_state_received && !link_.operating_state_undefined;
}

DvrkRobotIo::Problem DvrkRobotIo::diagnose(Timestamp now) const {
  if (link_.seen_items == 0) return Problem::kNoState;
  // A streamer without an item never starts sending it: named first, whatever the arm's state.
  std::uint32_t required = 0;
  for (const DvrkRequiredItem& r : kDvrkRequiredItems) required |= bit(r.item);
  const bool grace_over = first_heard_ && now - *first_heard_ >= cfg_.items_grace;
  if ((link_.seen_items & required) != required && grace_over) return Problem::kMissingItems;
  if ((link_.seen_items & bit(DvrkItem::kMeasuredJs)) != 0 && link_.heard_seq > 0) {
    if (link_.joint_count == 0) return Problem::kMeasuredInvalid;  // never powered: null joints
    if (link_.joint_count != kPsmJointCount) return Problem::kJointCount;
    if (!link_.joint_names_known) return Problem::kUnknownJoints;
    if (!state_.measured_js.valid || !state_.measured_js.position.all_finite()) {
      return Problem::kMeasuredInvalid;
    }
  }
  if (link_.operating_state_undefined) return Problem::kUndefined;
  if (!state_.operating_state_received) return Problem::kNoOperatingState;
  if ((link_.seen_items & bit(DvrkItem::kMeasuredJs)) == 0) return Problem::kNoState;
  return Problem::kNone;
}

void DvrkRobotIo::describe(Problem p) {
  std::string& m = state_.link_problem;
  switch (p) {
    case Problem::kNone:
      m.clear();
      break;
    case Problem::kNoState:
      m = "no measured_js from the arm streamer yet: its \"ip\"/\"port\" must be " +
          cfg_.arm_listen + " (check with: nc -lu " +
          cfg_.arm_listen.substr(0, cfg_.arm_listen.rfind(':')) + " " +
          cfg_.arm_listen.substr(cfg_.arm_listen.rfind(':') + 1) + ")";
      break;
    case Problem::kJointCount:
      m = "the tool streams " + std::to_string(link_.joint_count) +
          " joints (a snake-like or unknown tool): needlepick drives only 6-joint PSM tools such "
          "as "
          "the Large Needle Driver";
      break;
    case Problem::kUnknownJoints:
      m = "measured_js names are not the dVRK 2.x PSM joints (yaw, pitch, insertion, roll, "
          "wrist_pitch, wrist_yaw, or outer_yaw … before 2.3): unknown tool or dVRK version";
      break;
    case Problem::kMeasuredInvalid:
      m = "measured_js is not valid yet (Valid false): the arm is not powered or its encoders "
          "are not biased; enable it (through the system streamer) or power it in the dVRK "
          "console";
      break;
    case Problem::kNoOperatingState:
      m = "operating state unknown: no operating_state received; add {\"name\": "
          "\"operating_state\", \"type\": \"prmOperatingState\"} to the arm streamer's "
          "\"read-commands\" (as an event it arrives only when it changes)";
      break;
    case Problem::kUndefined:
      m = "the arm's operating state is UNDEFINED: it is not configured or started in the dVRK "
          "system";
      break;
    case Problem::kMissingItems:
      m = missing_items_message(link_.seen_items);
      described_missing_ = link_.seen_items;
      break;
  }
}

Status DvrkRobotIo::read(Timestamp now) {
  if (!active_) return Status{StatusCode::kUnavailable, "dvrk backend is not active"};
  const std::uint64_t reads = link_.counters.reads + 1;
  const std::uint64_t writes = link_.counters.writes;
  const std::uint64_t stale_transitions = link_.counters.stale_transitions;
  if (link_impl_.read_if_new(link_)) {
    const Timestamp last_update = state_.last_update;
    const bool was_stale = state_.stale;
    const std::uint64_t seq = state_.seq;
    // Copy-assignment into strings that already have room: no allocation.
    state_.operating_state = link_.robot.operating_state;
    state_.operating_state_received = link_.robot.operating_state_received;
    state_.measured_js = link_.robot.measured_js;
    state_.setpoint_js = link_.robot.setpoint_js;
    state_.measured_cp = link_.robot.measured_cp;
    state_.setpoint_cp = link_.robot.setpoint_cp;
    state_.jaw_measured_js = link_.robot.jaw_measured_js;
    state_.jaw_setpoint_js = link_.robot.jaw_setpoint_js;
    state_.last_update = last_update;
    state_.stale = was_stale;
    state_.seq = seq;
  }
  link_.counters.reads = reads;
  link_.counters.writes = writes;
  link_.counters.stale_transitions = stale_transitions;
  if (link_.heard_seq != seen_heard_seq_) {
    seen_heard_seq_ = link_.heard_seq;
    if (!first_heard_) first_heard_ = now;
    last_heard_ = now;
  }
  if (link_.update_seq != seen_update_seq_) {
    seen_update_seq_ = link_.update_seq;
    last_new_ = now;
    ++state_.seq;
  }
  const bool heard = first_heard_.has_value();
  // Fresh state: for an ENABLED arm, an item newer than the last of its kind (its clock runs);
  // otherwise any valid datagram (a DISABLED dVRK arm repeats one sample, stamp and all).
  if (heard) {
    state_.last_update = state_.operating_state.state == OperatingState::kEnabled && last_new_
                             ? *last_new_
                             : *last_heard_;
  }
  const bool stale = !heard || now - state_.last_update > cfg_.stale_after;
  if (stale && !state_.stale && heard) ++link_.counters.stale_transitions;
  state_.stale = stale;

  const Problem p = diagnose(now);
  if (p != problem_ || (p == Problem::kMissingItems && link_.seen_items != described_missing_)) {
    problem_ = p;
    describe(p);
    state_.link_problem_is_config = p == Problem::kJointCount || p == Problem::kUnknownJoints ||
                                    p == Problem::kUndefined || p == Problem::kMissingItems ||
                                    p == Problem::kNoOperatingState;
  }
  // Talking: a valid measured_js of a tool we drive and a defined operating state were heard,
  // so the arm knows where to hold and commands may go (motion needs more, see
  // check_motion_allowed).
  talking_ = (link_.seen_items & bit(DvrkItem::kMeasuredJs)) != 0 &&
             link_.joint_count == kPsmJointCount && link_.joint_names_known &&
             state_.measured_js.valid && state_.measured_js.position.all_finite() &&
             state_.operating_state_received && !link_.operating_state_undefined;
  if (stale) {
    return Status{StatusCode::kStale, heard ? "no state from the dvrk for longer than stale_after"
                                            : "no state received from the dvrk yet"};
  }
  if (p != Problem::kNone) return Status{StatusCode::kFailedPrecondition, state_.link_problem};
  return Status::ok();
}

bool DvrkRobotIo::post(const LinkCommand& c) { return link_impl_.post(c); }

Status DvrkRobotIo::write(Timestamp now) {
  if (!active_) return Status{StatusCode::kUnavailable, "dvrk backend is not active"};
  ++link_.counters.writes;
  // A full queue to the I/O thread is not an error of this write: what could not be posted stays
  // pending and goes out on a later tick (the newest setpoint replacing it). An I/O thread that
  // stays stuck stops delivering state too, and the state going stale is what holds the task.
  using K = LinkCommand::Kind;
  // Power and homing go to the system streamer once it and the arm's (defined) operating state
  // were heard: an arm that was never powered streams no valid joints yet.
  std::size_t posted_state = 0;
  for (; state_commands_allowed() && posted_state < queued_state_count_; ++posted_state) {
    K kind = K::kPowerOn;
    switch (queued_state_commands_[posted_state]) {
      case StateCommand::kEnable:
        kind = K::kPowerOn;
        break;
      case StateCommand::kHome:
        kind = K::kHome;
        break;
      case StateCommand::kDisable:
        kind = K::kPowerOff;
        break;
      default:
        continue;  // refused by state_command()
    }
    if (!post(LinkCommand{kind, {}, 0.0})) break;  // this one and the rest on the next tick
  }
  if (state_commands_allowed() && posted_state < queued_state_count_) {
    std::copy(queued_state_commands_.begin() + static_cast<std::ptrdiff_t>(posted_state),
              queued_state_commands_.begin() + static_cast<std::ptrdiff_t>(queued_state_count_),
              queued_state_commands_.begin());
    queued_state_count_ -= posted_state;
  } else {
    queued_state_count_ = 0;
  }
  if (!talking_) {
    // Nothing to the arm before a valid measured_js and a known operating state.
    pending_motion_.reset();
    pending_jaw_rad_.reset();
    hold_pending_ = false;
    return Status::ok();
  }
  if (hold_pending_ && post(LinkCommand{K::kHold, {}, 0.0})) {
    hold_pending_ = false;
    pending_motion_.reset();
    pending_jaw_rad_.reset();  // hold means the jaw too
  }
  if (hold_pending_) return Status::ok();  // no motion may overtake a hold not yet posted
  const bool servo_due =
      !last_servo_sent_ || now - *last_servo_sent_ >= servo_period_ || now < *last_servo_sent_;
  if (servo_due && (pending_motion_ || pending_jaw_rad_)) {
    if (pending_motion_ && post(*pending_motion_)) {
      if (pending_motion_->kind == K::kServoJp) ++servo_sent_;
      pending_motion_.reset();
    }
    if (pending_jaw_rad_ && post(LinkCommand{K::kJawServoJp, {}, *pending_jaw_rad_})) {
      pending_jaw_rad_.reset();
    }
    if (!pending_motion_ && !pending_jaw_rad_) {
      // Keep the rate on its grid; after a pause start afresh.
      last_servo_sent_ = (last_servo_sent_ && now - *last_servo_sent_ < 2 * servo_period_)
                             ? *last_servo_sent_ + servo_period_
                             : now;
    }
  }
  return Status::ok();
}

Status DvrkRobotIo::check_motion_allowed(std::string_view what) const {
  const std::string name(what);
  if (!active_) return Status{StatusCode::kUnavailable, name + ": dvrk backend is not active"};
  if (state_.stale) return Status{StatusCode::kStale, name + ": the robot state is stale"};
  if (problem_ != Problem::kNone) {
    return Status{StatusCode::kFailedPrecondition, name + ": " + state_.link_problem};
  }
  const OperatingStateReport& op = state_.operating_state;
  if (op.state == OperatingState::kFault) {
    return Status{StatusCode::kFault, name + ": the robot is in FAULT (" + op.sub_state + ")"};
  }
  if (op.state != OperatingState::kEnabled || !op.is_homed) {
    // kFault as the sim backend does, so that callers see the same code from either backend.
    return Status{StatusCode::kFault, name + ": the robot is not enabled and homed"};
  }
  return Status::ok();
}

Status DvrkRobotIo::state_command_supported(StateCommand command) const {
  switch (command) {
    case StateCommand::kEnable:
    case StateCommand::kHome:
    case StateCommand::kDisable:
      if (!cfg_.system_listen.empty()) return Status::ok();
      return Status{StatusCode::kFailedPrecondition,
                    std::string(state_command_name(command)) +
                        ": no system streamer is configured (robot_io.dvrk.system_listen); power "
                        "and home the arm in the dVRK console"};
    case StateCommand::kUnhome:
    case StateCommand::kPause:
    case StateCommand::kResume:
      break;
  }
  return Status{StatusCode::kFailedPrecondition,
                std::string(state_command_name(command)) +
                    ": not available through sawSocketStreamer (the arm's state_command takes a "
                    "string the streamer cannot pass); use the dVRK console"};
}

Status DvrkRobotIo::state_command(StateCommand command) {
  if (!active_) return Status{StatusCode::kUnavailable, "dvrk backend is not active"};
  if (Status s = state_command_supported(command); !s) return s;
  if (!link_.system_heard) {
    return Status{StatusCode::kUnavailable,
                  std::string(state_command_name(command)) +
                      ": the system streamer has not been heard yet (its \"ip\"/\"port\" must be " +
                      cfg_.system_listen + ")"};
  }
  if (!state_commands_allowed()) {
    return Status{StatusCode::kUnavailable, std::string(state_command_name(command)) +
                                                ": the arm's operating state is not known yet"};
  }
  if (queued_state_count_ == kMaxQueuedStateCommands) {
    return Status{StatusCode::kUnavailable, "too many state commands queued before write()"};
  }
  queued_state_commands_[queued_state_count_++] = command;
  return Status::ok();
}

Status DvrkRobotIo::servo_jp(const JointPositions& goal) {
  if (!goal.all_finite()) return Status{StatusCode::kInvalidArgument, "servo_jp: non-finite goal"};
  if (Status s = check_motion_allowed("servo_jp"); !s) return s;
  pending_motion_ = LinkCommand{LinkCommand::Kind::kServoJp, goal.to_array(), 0.0};
  return Status::ok();
}

Status DvrkRobotIo::move_jp(const JointPositions& goal) {
  if (!goal.all_finite()) return Status{StatusCode::kInvalidArgument, "move_jp: non-finite goal"};
  if (Status s = check_motion_allowed("move_jp"); !s) return s;
  pending_motion_ = LinkCommand{LinkCommand::Kind::kMoveJp, goal.to_array(), 0.0};
  // A trajectory goal is not a servo stream: it goes at the next write.
  last_servo_sent_.reset();
  return Status::ok();
}

Status DvrkRobotIo::jaw_servo_jp(double goal_rad) {
  if (!std::isfinite(goal_rad)) {
    return Status{StatusCode::kInvalidArgument, "jaw/servo_jp: non-finite goal"};
  }
  if (Status s = check_motion_allowed("jaw/servo_jp"); !s) return s;
  pending_jaw_rad_ = goal_rad;
  return Status::ok();
}

Status DvrkRobotIo::hold() {
  if (!active_) return Status{StatusCode::kUnavailable, "dvrk backend is not active"};
  if (!talking_) {
    return Status{StatusCode::kUnavailable, "hold: the arm has not been heard yet"};
  }
  hold_pending_ = true;
  return Status::ok();
}

std::unique_ptr<RobotIo> make_dvrk_robot_io(const DvrkRobotIoConfig& cfg) {
  return std::make_unique<DvrkRobotIo>(cfg);
}

}  // namespace needlepick
