#include "pipeline/realtime_runner.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <stdexcept>

#include "control/arm_bringup.h"

#include <opencv2/core/utility.hpp>

namespace needlepick::pipeline {
namespace {

/// An event's level from the state it leads to: a fault is an error, an abort a warning.
template <std::size_t N>
void copy_text(std::array<char, N>& out, const std::string& s) {
  const std::size_t n = std::min(s.size(), out.size() - 1);
  std::memcpy(out.data(), s.data(), n);
  out[n] = '\0';
}

}  // namespace

const char* thread_name(ThreadId id) {
  switch (id) {
    case ThreadId::kCapture:
      return "capture";
    case ThreadId::kTracking:
      return "tracking";
    case ThreadId::kEstimation:
      return "estimation";
    case ThreadId::kTask:
      return "task";
    case ThreadId::kControl:
      return "control";
  }
  return "unknown";
}

void update_robot_snapshot(RobotSnapshot& snap, const RobotState& state, Timestamp now) {
  snap.state = state.operating_state.state;
  snap.is_homed = state.operating_state.is_homed;
  snap.is_busy = state.operating_state.is_busy;
  // Copied only when changed (this runs at 1 kHz on the control thread).
  if (std::strncmp(snap.sub_state.data(), state.operating_state.sub_state.c_str(),
                   snap.sub_state.size() - 1) != 0) {
    copy_text(snap.sub_state, state.operating_state.sub_state);
  }
  if (std::strncmp(snap.link_problem.data(), state.link_problem.c_str(),
                   snap.link_problem.size() - 1) != 0) {
    copy_text(snap.link_problem, state.link_problem);
  }
  snap.link_problem_is_config = state.link_problem_is_config;
  snap.measured = state.measured_js.position;
  snap.setpoint = state.setpoint_js.position;
  snap.jaw_measured_rad = state.jaw_measured_js.position_rad;
  snap.jaw_setpoint_rad = state.jaw_setpoint_js.position_rad;
  snap.stale = state.stale;
  snap.stamp = now;
  snap.seq = state.seq;
}

RobotState RobotSnapshot::to_state() const {
  RobotState s;
  s.operating_state.state = state;
  s.operating_state.is_homed = is_homed;
  s.operating_state.is_busy = is_busy;
  s.operating_state.sub_state = std::string(sub_state.data());
  s.measured_js.position = measured;
  s.setpoint_js.position = setpoint;
  s.jaw_measured_js.position_rad = jaw_measured_rad;
  s.jaw_setpoint_js.position_rad = jaw_setpoint_rad;
  s.stale = stale;
  s.last_update = stamp;
  s.seq = seq;
  s.link_problem = std::string(link_problem.data());
  s.link_problem_is_config = link_problem_is_config;
  return s;
}

RealtimeRunner::RealtimeRunner(PipelineConfig config, std::unique_ptr<RobotIo> robot,
                               PsmModel model, StereoRig calibrated_rig, VisionConfig vision,
                               control::TaskConfig task, Pose X_RE, Pose X_RW,
                               std::unique_ptr<StereoSource> source)
    : config_(config),
      robot_(std::move(robot)),
      model_(std::move(model)),
      rig_(std::move(calibrated_rig)),
      vision_(std::move(vision)),
      needle_model_(vision_.needle),
      task_config_(std::move(task)),
      X_RE_(X_RE),
      X_RW_(X_RW),
      source_(std::move(source)),
      resync_(config_.resync),
      frame_check_(vision_.frame_check),
      tracker_triangulator_(rig_, vision_.triangulator),
      tracker_(rig_, needle_model_, tracker_triangulator_, vision_.detector, vision_.tracker),
      triangulator_(rig_, vision_.triangulator),
      estimator_(needle_model_, rig_, vision_.estimator),
      tool_triangulator_(rig_, vision_.triangulator),
      tool_observer_(rig_, tool_triangulator_),
      task_(model_, needle_model_, task_config_, X_RE_, X_RW_),
      joints_(model_, task_config_.joint_control) {
  if (!robot_) throw std::invalid_argument("pipeline: no robot backend");
  // The stages run on their own threads; OpenCV's internal pool (TBB) would compete with them
  // for the same cores and hide its synchronisation from ThreadSanitizer. Sequential OpenCV.
  cv::setNumThreads(0);
  if (!source_) throw std::invalid_argument("pipeline: no camera source");
  if (!(config_.control_rate_hz >= 10.0 && config_.control_rate_hz <= 5000.0)) {
    throw std::invalid_argument("pipeline: control_rate_hz must be in [10, 5000]");
  }
  // A source that knows its size before the first frame must deliver the calibrated one (the
  // others are checked frame by frame on the tracking thread).
  if (const cv::Size size = source_->image_size(); size.area() > 0 && size != rig_.image_size()) {
    throw std::invalid_argument(
        "pipeline: the camera delivers " + std::to_string(size.width) + "x" +
        std::to_string(size.height) + " images, the calibration is for " +
        std::to_string(rig_.image_size().width) + "x" + std::to_string(rig_.image_size().height));
  }
  backend_ = std::string(robot_->backend());
  for (auto& t : timing_) t = std::make_unique<LatestValue<TimingStats>>();
}

RealtimeRunner::~RealtimeRunner() { stop(); }

std::vector<std::string> RealtimeRunner::start() {
  if (running_.exchange(true)) return {};
  stop_ = false;
  warnings_.clear();
  {
    const std::lock_guard<std::mutex> lock(warnings_mutex_);
    if (config_.lock_memory) {
      const std::string w = lock_memory();
      if (!w.empty()) warnings_.push_back(w);
    }
  }
  // A backend that cannot configure or activate (a port taken, a config the arm refuses) stops
  // start-up: no thread starts on a robot that is not there.
  if (Status s = robot_->configure(); !s) {
    running_ = false;
    throw std::runtime_error("robot configure: " + s.message());
  }
  if (Status s = robot_->activate(); !s) {
    (void)robot_->deactivate();  // best effort: it was configured
    running_ = false;
    throw std::runtime_error("robot activate: " + s.message());
  }
  threads_.emplace_back([this] { control_loop(); });
  threads_.emplace_back([this] { task_loop(); });
  threads_.emplace_back([this] { estimation_loop(); });
  threads_.emplace_back([this] { tracking_loop(); });
  threads_.emplace_back([this] { capture_loop(); });
  // Give the control thread a moment to report whether real-time settings were refused.
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  const std::lock_guard<std::mutex> lock(warnings_mutex_);
  return warnings_;
}

void RealtimeRunner::stop() {
  if (!running_.load()) return;
  stop_ = true;
  for (std::atomic<std::uint32_t>* sig : {&frames_signal_, &tracked_signal_, &perceived_signal_}) {
    signal(*sig);
  }
  for (std::thread& t : threads_) {
    if (t.joinable()) t.join();
  }
  threads_.clear();
  // Hold where the arm is, then let the backend go (the dVRK keeps holding its last setpoint).
  (void)robot_->hold();
  (void)robot_->write(monotonic_now());
  (void)robot_->deactivate();
  running_ = false;
}

void RealtimeRunner::emit(RuntimeEvent e) { events_.try_push(std::move(e)); }

void RealtimeRunner::publish_timing(ThreadId id, const TimingStats& s) {
  timing_[static_cast<std::size_t>(id)]->write(s);
}

PipelineTiming RealtimeRunner::timing() {
  PipelineTiming t;
  for (std::size_t i = 0; i < kThreadCount; ++i) t.threads[i] = timing_[i]->read();
  t.frame_drops = frames_.rejected();
  t.tracked_drops = tracked_.rejected();
  t.perception_drops = perceived_.rejected();
  t.event_drops = events_.rejected();
  t.frame_depth = frames_.size();
  t.tracked_depth = tracked_.size();
  t.perception_depth = perceived_.size();
  t.glass_to_servo_median_s = g2s_median_s_.load();
  t.glass_to_servo_p99_s = g2s_p99_s_.load();
  t.glass_to_servo_count = g2s_count_.load();
  return t;
}

// ---------------------------------------------------------------------------------------------

void RealtimeRunner::control_loop() {
  const std::string warning = apply_realtime(config_.control_realtime);
  if (!warning.empty()) {
    const std::lock_guard<std::mutex> lock(warnings_mutex_);  // once, before the loop
    warnings_.push_back("control thread: " + warning);
  }
  const Duration period = from_seconds(1.0 / config_.control_rate_hz);
  ThreadTiming timing(to_seconds(period));
  LatencyHistogram g2s;
  std::uint64_t last_target_seq = 0;
  control::JointTarget target;
  RobotSnapshot snap;
  Timestamp deadline = monotonic_now();
  control::ArmBringup bringup;
  std::uint64_t tick = 0;
  while (!stop_.load(std::memory_order_relaxed)) {
    deadline += period;
    sleep_until(deadline);
    const Timestamp now = monotonic_now();
    timing.begin(now, std::max(0.0, to_seconds(now - deadline)));
    if (now - deadline > 10 * period) deadline = now;  // do not try to catch up after a stall

    // A failed read leaves the state stale or unusable: the joint stage then commands nothing
    // and the task holds (it sees robot.stale / the link problem).
    if (!robot_->read(now).is_ok()) ++snap.read_errors;
    const RobotState& state = robot_->state();
    if (config_.on_robot_state) config_.on_robot_state(state);
    while (const std::optional<StateCommand> c = state_commands_.try_pop()) {
      if (!robot_->state_command(*c).is_ok()) ++snap.command_errors;
      if (*c == StateCommand::kEnable && config_.auto_enable) {
        bringup.start_after_enable(now);
      } else if (*c != StateCommand::kHome) {
        bringup.cancel();  // the operator decides now
      }
    }
    // At start, the arm as found decides: enable and home it, or leave a FAULT for the
    // operator. Each command is repeated until the arm answers (a lossy link can drop it).
    if (tick == 0 && config_.auto_enable) bringup.start(now);
    if (const std::optional<StateCommand> c = bringup.step(now, state)) {
      if (!robot_->state_command(*c).is_ok()) ++snap.command_errors;  // repeated by bring-up
      bringup_retries_.store(bringup.retries(), std::memory_order_relaxed);
    }
    if (bringup.found_fault()) bringup_found_fault_.store(true, std::memory_order_relaxed);
    if (target_.read_if_new(target) && target.seq != last_target_seq) {
      last_target_seq = target.seq;
      if (target.source_stamp.count() > 0 && now > target.source_stamp) {
        g2s.add(to_seconds(now - target.source_stamp));
      }
      joints_.set_target(target);
    }
    const control::JointControlTick jt = joints_.step(now, state, *robot_);
    // A refused servo command or a failed write (the backend could not send what the joint
    // stage wrote) is counted; the task thread turns it into FAULT, and FAULT holds.
    if (!jt.command.is_ok()) ++snap.write_errors;
    if (!robot_->write(now).is_ok()) ++snap.write_errors;

    update_robot_snapshot(snap, state, now);
    snap.joint_mode = jt.mode;
    snap.link = robot_->counters();
    robot_for_task_.write(snap);
    if (tick % 10 == 0) robot_for_server_.write(snap);
    timing.end(monotonic_now());
    if (config_.on_control_tick) config_.on_control_tick(tick);
    if (tick % 100 == 0) {
      publish_timing(ThreadId::kControl, timing.stats());
      g2s_median_s_ = g2s.quantile(0.5);
      g2s_p99_s_ = g2s.quantile(0.99);
      g2s_count_ = g2s.count();
    }
    ++tick;
  }
  publish_timing(ThreadId::kControl, timing.stats());
}

void RealtimeRunner::capture_loop() {
  // Recorded sources (and the simulator) are paced at their frame rate; a live one blocks in
  // next() until the driver has a frame.
  const std::optional<Duration> period = source_->frame_period();
  const bool paced_by_consumer = source_->paced_by_consumer();
  ThreadTiming timing(period ? to_seconds(*period) : 0.0);
  Timestamp deadline = monotonic_now();
  CameraSnapshot camera;
  while (!stop_.load(std::memory_order_relaxed)) {
    if (period) {
      deadline += *period;
      sleep_until(deadline);
    }
    // A recording played at full speed: the next pair once tracking has taken one, so that
    // none is dropped for a full queue.
    while (paced_by_consumer && frames_.size() >= frames_.capacity() &&
           !stop_.load(std::memory_order_relaxed)) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    const Timestamp now = monotonic_now();
    timing.begin(now, period ? std::max(0.0, to_seconds(now - deadline)) : 0.0);
    if (period && now - deadline > 5 * *period) deadline = now;
    Result<StereoFrame> r = source_->next(now);
    const StereoSourceStats& stats = source_->stats();
    camera.pairs = stats.pairs_delivered;
    camera.unpaired = stats.unpaired;
    camera.out_of_sync = stats.out_of_sync;
    camera.bad_frames = stats.bad_frames;
    camera.exhausted = source_->exhausted();
    if (!r) {
      ++camera.source_errors;
      copy_text(camera.last_source_error, r.status().message());
      camera_for_server_.write(camera);
      timing.end(monotonic_now());
      if (camera.exhausted) break;
      continue;
    }
    StereoFrame f = std::move(r).value();
    // Stamped on arrival, on the pipeline's clock: latency counts from when the pair was
    // handed over (after rendering, for the simulator).
    f.capture_stamp = monotonic_now();
    camera.last_skew_s = to_seconds(f.left_source_stamp - f.right_source_stamp);
    camera_for_server_.write(camera);
    FrameSnapshot shown;
    shown.seq = f.seq;
    shown.capture_stamp = f.capture_stamp;
    shown.left = f.left;
    shown.right = f.right;
    frame_for_server_.write(shown);
    frames_.try_push(std::move(f));
    signal(frames_signal_);
    timing.end(monotonic_now());
    publish_timing(ThreadId::kCapture, timing.stats());
  }
  publish_timing(ThreadId::kCapture, timing.stats());
}

void RealtimeRunner::tracking_loop() {
  ThreadTiming timing(0.0);
  FrameChecksSnapshot checks;
  const auto refuse = [&](std::uint64_t& counter, const std::string& why) {
    ++counter;
    copy_text(checks.last_refusal, why);
    checks.repaired = resync_.repaired();
    checks_for_server_.write(checks);
  };
  while (!stop_.load(std::memory_order_relaxed)) {
    const std::uint32_t seen = frames_signal_.load(std::memory_order_acquire);
    if (stop_.load()) break;  // stop() sets stop_ before it signals: never a lost wake-up
    std::optional<StereoFrame> f = frames_.try_pop();
    if (!f) {
      frames_signal_.wait(seen);  // futex wait: wakes at the next push (or stop)
      continue;
    }
    timing.begin(monotonic_now());
    // The same checks as the lock-step trial's Perception::step: the eyes re-paired by their
    // stamps, then a frozen camera and skewed eyes refused before the tracker sees the pair.
    // A refused pair produces no output, so the needle estimate ages until the task holds.
    if (f->left.type() != CV_8UC3 || f->right.type() != CV_8UC3 ||
        f->left.size() != rig_.image_size() || f->right.size() != rig_.image_size()) {
      refuse(checks.refused_format, "frame is not 8-bit BGR of the calibrated size " +
                                        std::to_string(rig_.image_size().width) + "x" +
                                        std::to_string(rig_.image_size().height));
      timing.end(monotonic_now());
      continue;
    }
    std::optional<StereoFrame> paired = resync_.push(*f);
    if (!paired) {
      refuse(checks.refused_unpaired, "no left/right pair with matching stamps");
      timing.end(monotonic_now());
      continue;
    }
    if (Status s = frame_check_.check(*paired); !s) {
      refuse(s.code() == StatusCode::kUnavailable ? checks.refused_frozen : checks.refused_skew,
             s.message());
      timing.end(monotonic_now());
      continue;
    }
    ++checks.checked;
    checks.repaired = resync_.repaired();
    checks_for_server_.write(checks);
    TrackedFrame t;
    t.frame.seq = paired->seq;
    t.frame.capture_stamp = paired->capture_stamp;
    t.frame.left = paired->left;
    t.frame.right = paired->right;
    tracker_.step(t.frame.left, t.frame.right, t.frame.capture_stamp, t.observation);
    tracked_.try_push(std::move(t));
    signal(tracked_signal_);
    timing.end(monotonic_now());
    publish_timing(ThreadId::kTracking, timing.stats());
  }
}

void RealtimeRunner::estimation_loop() {
  ThreadTiming timing(0.0);
  while (!stop_.load(std::memory_order_relaxed)) {
    const std::uint32_t seen = tracked_signal_.load(std::memory_order_acquire);
    if (stop_.load()) break;  // stop() sets stop_ before it signals: never a lost wake-up
    std::optional<TrackedFrame> t = tracked_.try_pop();
    if (!t) {
      tracked_signal_.wait(seen);
      continue;
    }
    timing.begin(monotonic_now());
    PerceivedFrame p;
    p.frame = std::move(t->frame);
    PerceptionOutput& out = p.output;
    out.seq = p.frame.seq;
    out.capture_stamp = p.frame.capture_stamp;
    out.observation = t->observation;
    estimate_needle(triangulator_, estimator_, needle_model_, out, &p.frame.left, &p.frame.right);
    out.output_stamp = monotonic_now();
    out.latency =
        out.output_stamp > out.capture_stamp ? out.output_stamp - out.capture_stamp : Duration{0};
    PerceptionSnapshot snap;
    snap.valid = true;
    snap.output = out;
    perception_for_server_.write(snap);
    PerceivedSnapshot shown;
    shown.frame = p.frame;  // the images are shared, not copied
    shown.perception = snap;
    perceived_for_server_.write(shown);
    perceived_.try_push(std::move(p));
    signal(perceived_signal_);
    timing.end(monotonic_now());
    publish_timing(ThreadId::kEstimation, timing.stats());
  }
}

}  // namespace needlepick::pipeline
