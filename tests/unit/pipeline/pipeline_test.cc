// The real-time pipeline with the simulated dVRK and camera: a grasp from start to
// DONE on the steady clock; commands, replies and events through the queues; the 1 kHz control
// thread makes no heap allocation in its steady state; stop holds and joins. Runs under TSan.
#include <catch2/catch.hpp>
#include <chrono>
#include <thread>

#include "app/run_command.h"
#include "app/system_config.h"
#include "control/task_config.h"
#include "firmware_sim/backend/sim_robot_io.h"
#include "firmware_sim/streamer/udp_streamer.h"
#include "robot_io/dvrk_robot_io.h"
#include "support/allocation_counter.h"
#include "support/shipped_config.h"
#include "vision/vision_config.h"

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wnull-dereference"  // g++ 12 false positive inside Asio
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/udp.hpp>
#pragma GCC diagnostic pop

using namespace needlepick;
using namespace std::chrono_literals;

// Under ThreadSanitizer the stages run 5–15x slower: perception then takes longer than the
// task's 0.2 s freshness limit and the task (correctly) holds on a stale needle. The TSan run is
// there to find races across the real threads; it checks the task ran and stopped, not that the
// grasp succeeded.
#if defined(__SANITIZE_THREAD__)
constexpr bool kSlowSanitizer = true;
#else
constexpr bool kSlowSanitizer = false;
#endif

namespace {

/// The shipped files `run` loads by default.
app::RunFiles shipped_run_files() {
  app::RunFiles files;
  files.config_dir = shipped_config_dir();
  return files;
}

struct AllocationWindow {
  // Ticks [from, to) of the control thread are counted.
  std::atomic<std::uint64_t> from{1500}, to{0};
  std::atomic<std::size_t> at_from{0}, at_to{0};
  std::atomic<bool> done{false};
};

std::unique_ptr<pipeline::RealtimeRunner> make(AllocationWindow* window,
                                               const app::SystemConfig* config = nullptr) {
  const app::SystemConfig cfg =
      config != nullptr
          ? *config
          : app::load_system_config(app::default_system_config_path(shipped_config_dir()));
  pipeline::PipelineConfig pc;
  // SCHED_FIFO when permitted (it falls back with a warning): a 1 kHz loop on a shared 2-core
  // machine otherwise misses the simulated dVRK's 30 ms watchdog now and then.
  pc.control_realtime.fifo_priority = 50;
  if (window != nullptr) {
    pc.on_control_tick = [window](std::uint64_t tick) {
      if (tick == window->from.load()) window->at_from = testing::thread_allocation_count();
      if (tick == window->to.load()) {
        window->at_to = testing::thread_allocation_count();
        window->done = true;
      }
    };
  }
  return app::make_pipeline(cfg, shipped_run_files(), pc);
}

bool wait_until(pipeline::RealtimeRunner& r, const std::function<bool()>& ok,
                std::chrono::seconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    if (ok()) return true;
    std::this_thread::sleep_for(10ms);
  }
  (void)r;
  return ok();
}

/// The arm fresh, ENABLED, homed and still (the bring-up done).
bool wait_ready(pipeline::RealtimeRunner& r) {
  return wait_until(
      r,
      [&] {
        const pipeline::RobotSnapshot& s = r.robot();
        return !s.stale && s.state == OperatingState::kEnabled && s.is_homed && !s.is_busy;
      },
      20s);
}

}  // namespace

TEST_CASE("pipeline: a real-time grasp with the simulated dVRK, commands and events",
          "[pipeline][threaded]") {
  AllocationWindow window;
  window.from = 1500;
  window.to = 3500;
  std::unique_ptr<pipeline::RealtimeRunner> runner = make(&window);
  runner->start();
  REQUIRE(wait_ready(*runner));

  // A command refused in the current state gets a reply naming it.
  REQUIRE(runner->post({1, pipeline::CommandKind::kReset}));
  std::optional<pipeline::CommandReply> reply;
  REQUIRE(wait_until(
      *runner, [&] { return (reply = runner->poll_reply()).has_value(); }, 5s));
  CHECK(reply->id == 1);
  CHECK(reply->status.is_ok());  // IDLE → IDLE is allowed
  REQUIRE(runner->post({2, pipeline::CommandKind::kStartGrasp}));
  REQUIRE(wait_until(
      *runner, [&] { return (reply = runner->poll_reply()).has_value(); }, 5s));
  CHECK(reply->status.is_ok());
  REQUIRE(runner->post({3, pipeline::CommandKind::kStartGrasp}));
  REQUIRE(wait_until(
      *runner, [&] { return (reply = runner->poll_reply()).has_value(); }, 5s));
  CHECK(reply->status.code() == StatusCode::kFailedPrecondition);

  std::vector<pipeline::RuntimeEvent> events;
  bool finished = false;
  std::string outcome;
  wait_until(
      *runner,
      [&] {
        while (std::optional<pipeline::RuntimeEvent> e = runner->poll_event()) {
          if (e->type == "task_finished") {
            finished = true;
            outcome = e->detail;
          }
          events.push_back(*e);
        }
        return finished;
      },
      60s);
  std::string trail;
  for (const auto& e : events) trail += e.from + "->" + e.to + " " + e.reason + "; ";
  INFO("events: " << trail);
  REQUIRE(finished);
  if (kSlowSanitizer) {
    WARN("ThreadSanitizer build: the grasp outcome (" << outcome << ") is not checked");
  } else {
    CHECK(outcome == "grasped");
    CHECK(runner->task().telemetry.state == control::TaskState::kDone);
  }
  bool saw_following = false;
  for (const auto& e : events) saw_following = saw_following || e.to == "FOLLOWING";
  CHECK(saw_following);

  // Timing figures were published by every thread.
  const pipeline::PipelineTiming t = runner->timing();
  for (std::size_t i = 0; i < pipeline::kThreadCount; ++i) {
    INFO(pipeline::thread_name(static_cast<pipeline::ThreadId>(i)));
    CHECK(t.threads[i].iterations > 0);
  }
  if (!kSlowSanitizer) CHECK(t.glass_to_servo_count > 0);

  // The control thread's steady state (bring-up done, a grasp under way) allocated nothing.
  REQUIRE(wait_until(
      *runner, [&] { return window.done.load(); }, 30s));
  CHECK(window.at_to.load() - window.at_from.load() == 0);

  runner->stop();
  CHECK_FALSE(runner->running());
  runner->stop();  // idempotent
}

TEST_CASE("pipeline: abort holds, and stop without a grasp is clean", "[pipeline][threaded]") {
  std::unique_ptr<pipeline::RealtimeRunner> runner = make(nullptr);
  runner->start();
  REQUIRE(wait_ready(*runner));
  REQUIRE(runner->post({1, pipeline::CommandKind::kStartGrasp}));
  std::this_thread::sleep_for(500ms);
  REQUIRE(runner->post({2, pipeline::CommandKind::kAbort}));
  std::optional<pipeline::CommandReply> reply;
  int replies = 0;
  wait_until(
      *runner,
      [&] {
        while ((reply = runner->poll_reply())) ++replies;
        return replies >= 2;
      },
      5s);
  CHECK(replies == 2);
  REQUIRE(wait_until(
      *runner, [&] { return runner->task().telemetry.state == control::TaskState::kAborted; }, 5s));
  // Holding: the setpoint stops changing.
  std::this_thread::sleep_for(300ms);
  const JointPositions a = runner->robot().setpoint;
  std::this_thread::sleep_for(300ms);
  const JointPositions b = runner->robot().setpoint;
  CHECK((a.vector() - b.vector()).norm() < 1e-9);
  CHECK(runner->robot().state == OperatingState::kEnabled);
  runner->stop();
}

namespace {

std::uint16_t free_udp_port() {
  boost::asio::io_context io;
  boost::asio::ip::udp::socket s(
      io, boost::asio::ip::udp::endpoint(boost::asio::ip::make_address("127.0.0.1"), 0));
  return s.local_endpoint().port();
}

}  // namespace

TEST_CASE("pipeline: the control thread allocates nothing with the dvrk backend over loopback",
          "[pipeline][threaded][dvrk]") {
  // The simulated arm behind the sawSocketStreamer emulation, stepped at 1 kHz on the steady
  // clock by a thread of the test (as firmware_sim does), and needlepick's dvrk backend bound to
  // the ports the emulation sends to.
  // What is counted is the control thread's allocations, not the simulated arm: under TSan
  // (5-15 times slower) the arm faulted "watchdog" during bring-up, with its 30 ms watchdog
  // (gaps of this test's stepping thread and the backend's sends) and, with the realistic arm's
  // error model stepped every PID tick, even with a 0.5 s one (measured at this commit's
  // parent). So: the ideal arm and a 0.5 s watchdog. The 30 ms watchdog is tested in
  // sim_robot_io_test, the realistic arm in firmware_sim_arm_test and the closed-loop tests.
  const std::filesystem::path firmware_file =
      default_firmware_sim_config_path(shipped_config_dir());
  sim_arm::FirmwareSimConfig firmware =
      sim_arm::load_firmware_sim_config(firmware_file, shipped_config_dir());
  sim_arm::make_ideal(firmware);
  firmware.arm.watchdog_timeout_s = 0.5;
  std::unique_ptr<sim_backend::SimRobotIo> arm =
      sim_backend::make_sim_robot_io(firmware, firmware_file, 1);
  REQUIRE(arm->configure().is_ok());
  REQUIRE(arm->activate().is_ok());
  const std::uint16_t arm_port = free_udp_port();
  const std::uint16_t system_port = free_udp_port();
  sim_streamer::UdpStreamerConfig streamer_cfg;
  streamer_cfg.arm = sim_streamer::load_streamer_config(
      std::filesystem::path(NEEDLEPICK_SOURCE_DIR) / "config/dvrk/streamer-PSM1.json");
  streamer_cfg.arm.port = arm_port;
  streamer_cfg.system = sim_streamer::load_streamer_config(
      std::filesystem::path(NEEDLEPICK_SOURCE_DIR) / "config/dvrk/streamer-system.json");
  streamer_cfg.system->port = system_port;
  sim_streamer::UdpStreamer streamer(*arm, streamer_cfg);
  REQUIRE(streamer.open().is_ok());
  std::atomic<bool> stop{false};
  std::thread robot_thread([&] {
    const SteadyClock clock;
    Timestamp sim_now{0};
    while (!stop.load()) {
      const Timestamp now = clock.now();
      // Catch up at most 50 ms at once, as firmware_sim (a stall must not trip the watchdog).
      if (now - sim_now > 50ms) sim_now = now - 50ms;
      while (sim_now < now) {
        sim_now += 1ms;
        (void)streamer.step(sim_now);
      }
      std::this_thread::sleep_for(1ms);
    }
  });

  app::SystemConfig cfg =
      app::load_system_config(app::default_system_config_path(shipped_config_dir()));
  cfg.robot_io.backend = "dvrk";
  cfg.robot_io.dvrk.arm_listen = "127.0.0.1:" + std::to_string(arm_port);
  cfg.robot_io.dvrk.system_listen = "127.0.0.1:" + std::to_string(system_port);
  cfg.robot_io.dvrk.stale_after = 200ms;  // a loaded 2-core machine; not what is tested
  AllocationWindow window;
  window.from = std::numeric_limits<std::uint64_t>::max();
  window.to = std::numeric_limits<std::uint64_t>::max();
  std::unique_ptr<pipeline::RealtimeRunner> runner = make(&window, &cfg);
  runner->start();
  const bool up = wait_until(
      *runner,
      [&] {
        const pipeline::RobotSnapshot& r = runner->robot();
        return !r.stale && r.state == OperatingState::kEnabled && r.is_homed && !r.is_busy;
      },
      30s);
  INFO("link problem: " << runner->robot().link_problem.data() << "; arm state "
                        << static_cast<int>(runner->robot().state) << " ("
                        << runner->robot().sub_state.data() << "), homed "
                        << runner->robot().is_homed);
  REQUIRE(up);
  CHECK(runner->backend() == "dvrk");
  // Count 2000 ticks of the steady state, a second or more after bring-up: holding, servo_jp
  // at 100 Hz, the I/O thread decoding the stream. A window in which the link went stale is
  // not the steady state (the error paths build their messages): on a loaded 2-core machine the
  // emulation's thread can stall past stale_after, so such a window is counted again, up to
  // three times. A window without a stale episode must allocate nothing.
  bool counted_clean = false;
  for (int attempt = 0; attempt < 3 && !counted_clean; ++attempt) {
    window.done = false;
    // The control thread's tick counter is published with its timing every 100 ticks: start
    // the window at least 1000 ticks after the present one.
    const std::uint64_t iterations =
        runner->timing().threads[static_cast<std::size_t>(pipeline::ThreadId::kControl)].iterations;
    const std::uint64_t from = (iterations / 1000 + 2) * 1000;
    const std::uint64_t stale_before = runner->robot().link.stale_transitions;
    window.to = from + 2000;
    window.from = from;
    REQUIRE(wait_until(
        *runner, [&] { return window.done.load(); }, 30s));
    // The snapshot is published after the tick that closed the window: wait for a later one.
    std::this_thread::sleep_for(100ms);
    const pipeline::RobotSnapshot after = runner->robot();
    if (after.link.stale_transitions != stale_before || after.stale) {
      WARN("attempt " << attempt << ": the link went stale during the window ("
                      << (after.link.stale_transitions - stale_before)
                      << " episodes); counted again");
      continue;
    }
    counted_clean = true;
    INFO("attempt " << attempt);
    CHECK(window.at_to.load() - window.at_from.load() == 0);
  }
  CHECK(counted_clean);
  const pipeline::RobotSnapshot r = runner->robot();
  CHECK_FALSE(r.stale);
  CHECK(r.link.messages_received > 0);
  runner->stop();
  stop = true;
  robot_thread.join();
  CHECK(streamer.counters().servo_jp_executed > 0);
  CHECK(streamer.counters().commands_refused == 0);
}

TEST_CASE("pipeline: enable and home without a system streamer are refused with what to do",
          "[pipeline][threaded][dvrk]") {
  app::SystemConfig cfg =
      app::load_system_config(app::default_system_config_path(shipped_config_dir()));
  cfg.robot_io.backend = "dvrk";
  cfg.robot_io.dvrk.arm_listen = "127.0.0.1:" + std::to_string(free_udp_port());
  cfg.robot_io.dvrk.system_listen.clear();
  std::unique_ptr<pipeline::RealtimeRunner> runner = make(nullptr, &cfg);
  runner->start();
  for (const auto kind : {pipeline::CommandKind::kEnable, pipeline::CommandKind::kHome}) {
    REQUIRE(runner->post({7, kind}));
    std::optional<pipeline::CommandReply> reply;
    REQUIRE(wait_until(
        *runner, [&] { return (reply = runner->poll_reply()).has_value(); }, 5s));
    CHECK(reply->status.code() == StatusCode::kFailedPrecondition);  // JSON-RPC −32002
    CHECK_THAT(reply->status.message(), Catch::Contains("dVRK console"));
  }
  CHECK(runner->robot().stale);  // nothing streams here: the arm was never heard
  runner->stop();
}

namespace {

/// The configured backend with faults switched on from the test: servo commands refused (as a
/// backend that has just seen the arm leave ENABLED answers), or writes failing (a link that
/// cannot send).
class FaultyRobotIo final : public RobotIo {
 public:
  explicit FaultyRobotIo(std::unique_ptr<RobotIo> inner) : inner_(std::move(inner)) {}
  Status configure() override { return inner_->configure(); }
  Status activate() override { return inner_->activate(); }
  Status deactivate() override { return inner_->deactivate(); }
  Status read(Timestamp now) override { return inner_->read(now); }
  Status write(Timestamp now) override {
    if (fail_writes.load()) return Status(StatusCode::kUnavailable, "write: link down");
    return inner_->write(now);
  }
  const RobotState& state() const override { return inner_->state(); }
  RobotIoCounters counters() const override { return inner_->counters(); }
  Status state_command(StateCommand c) override { return inner_->state_command(c); }
  Status servo_jp(const JointPositions& goal) override {
    if (refuse_servo.load()) return Status(StatusCode::kUnavailable, "servo_jp: not enabled");
    return inner_->servo_jp(goal);
  }
  Status jaw_servo_jp(double goal_rad) override { return inner_->jaw_servo_jp(goal_rad); }
  Status move_jp(const JointPositions& goal) override { return inner_->move_jp(goal); }
  Status hold() override { return inner_->hold(); }
  Status state_command_supported(StateCommand c) const override {
    return inner_->state_command_supported(c);
  }
  std::string_view backend() const override { return inner_->backend(); }

  std::atomic<bool> refuse_servo{false}, fail_writes{false};

 private:
  std::unique_ptr<RobotIo> inner_;
};

}  // namespace

TEST_CASE("pipeline: a refused servo command or a failed write faults the task and holds",
          "[pipeline][threaded]") {
  const bool refuse = GENERATE(true, false);
  INFO((refuse ? "servo_jp refused" : "write failing"));
  FaultyRobotIo* faulty = nullptr;
  const app::SystemConfig cfg =
      app::load_system_config(app::default_system_config_path(shipped_config_dir()));
  pipeline::PipelineConfig pc;
  pc.control_realtime.fifo_priority = 50;
  std::unique_ptr<pipeline::RealtimeRunner> runner =
      app::make_pipeline(cfg, shipped_run_files(), pc, {}, [&](std::unique_ptr<RobotIo> inner) {
        auto f = std::make_unique<FaultyRobotIo>(std::move(inner));
        faulty = f.get();
        return f;
      });
  REQUIRE(faulty != nullptr);
  (void)runner->start();
  REQUIRE(wait_ready(*runner));
  REQUIRE(runner->post({1, pipeline::CommandKind::kStartGrasp}));
  REQUIRE(wait_until(
      *runner, [&] { return runner->task().telemetry.state != control::TaskState::kIdle; }, 5s));
  std::this_thread::sleep_for(300ms);  // under way
  if (refuse) {
    faulty->refuse_servo = true;
  } else {
    faulty->fail_writes = true;
  }
  std::optional<pipeline::RuntimeEvent> fault;
  REQUIRE(wait_until(
      *runner,
      [&] {
        while (std::optional<pipeline::RuntimeEvent> e = runner->poll_event()) {
          if (e->type == "task_state" && e->to == "FAULT") fault = e;
        }
        return fault.has_value();
      },
      5s));
  CHECK(fault->reason == "robot_io_error");
  CHECK(fault->level == "error");
  CHECK_THAT(fault->detail, Catch::Contains("failed commands or writes"));
  // The task thread saw the errors in its own robot snapshot; the one the runner publishes for
  // status may come a round later.
  CHECK(wait_until(
      *runner, [&] { return runner->robot().write_errors > 0; }, 2s));
  // FAULT holds: with the backend working again, the arm stays where it is.
  faulty->refuse_servo = false;
  faulty->fail_writes = false;
  std::this_thread::sleep_for(200ms);
  const JointPositions q0 = runner->robot().measured;
  std::this_thread::sleep_for(500ms);
  CHECK((runner->robot().measured.vector() - q0.vector()).norm() < 1e-3);
  CHECK(runner->task().telemetry.state == control::TaskState::kFault);
  runner->stop();
}
