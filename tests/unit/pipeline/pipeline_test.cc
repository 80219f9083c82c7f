// The real-time pipeline (issue 7) with the simulated dVRK and camera: a grasp from start to
// DONE on the steady clock; commands, replies and events through the queues; the 1 kHz control
// thread makes no heap allocation in its steady state; stop holds and joins. Runs under TSan.
#include <catch2/catch.hpp>
#include <chrono>
#include <thread>

#include "app/run_command.h"
#include "app/system_config.h"
#include "control/task_config.h"
#include "support/allocation_counter.h"
#include "vision/vision_config.h"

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

struct AllocationWindow {
  // Ticks [from, to) of the control thread are counted.
  std::uint64_t from = 1500, to = 0;
  std::atomic<std::size_t> at_from{0}, at_to{0};
  std::atomic<bool> done{false};
};

std::unique_ptr<pipeline::RealtimeRunner> make(AllocationWindow* window) {
  const app::SystemConfig cfg = app::load_system_config(app::default_system_config_path());
  pipeline::PipelineConfig pc;
  // SCHED_FIFO when permitted (it falls back with a warning): a 1 kHz loop on a shared 2-core
  // machine otherwise misses the simulated dVRK's 30 ms watchdog now and then.
  pc.control_realtime.fifo_priority = 50;
  if (window != nullptr) {
    pc.on_control_tick = [window](std::uint64_t tick) {
      if (tick == window->from) window->at_from = testing::thread_allocation_count();
      if (tick == window->to) {
        window->at_to = testing::thread_allocation_count();
        window->done = true;
      }
    };
  }
  return app::make_pipeline(cfg, app::RunFiles{}, pc);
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

}  // namespace

TEST_CASE("pipeline: a real-time grasp with the simulated dVRK, commands and events",
          "[pipeline][threaded]") {
  AllocationWindow window;
  window.from = 1500;
  window.to = 3500;
  std::unique_ptr<pipeline::RealtimeRunner> runner = make(&window);
  runner->start();
  REQUIRE(wait_until(
      *runner,
      [&] {
        const pipeline::RobotSnapshot& s = runner->robot();
        return !s.stale && s.state == OperatingState::kEnabled && s.is_homed && !s.is_busy;
      },
      20s));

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
  REQUIRE(wait_until(
      *runner,
      [&] {
        const pipeline::RobotSnapshot& s = runner->robot();
        return !s.stale && s.state == OperatingState::kEnabled && s.is_homed && !s.is_busy;
      },
      20s));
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
