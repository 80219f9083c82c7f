// ArmBringup: enable then home, each repeated until the arm answers (a lossy link drops
// commands), and never a recovery from a fault of the arm's own.
#include "control/arm_bringup.h"

#include <catch2/catch.hpp>

namespace needlepick::control {
namespace {

using std::chrono::milliseconds;

RobotState arm(OperatingState s, bool homed = false, bool busy = false, bool stale = false) {
  RobotState r;
  r.operating_state.state = s;
  r.operating_state.is_homed = homed;
  r.operating_state.is_busy = busy;
  r.stale = stale;
  r.operating_state_received = true;
  return r;
}

Timestamp ms(int t) { return milliseconds(t); }

}  // namespace

TEST_CASE("ArmBringup repeats a lost enable and a lost home until the arm answers",
          "[control][bringup]") {
  ArmBringup b(milliseconds(200));
  b.start(ms(0));
  const RobotState disabled = arm(OperatingState::kDisabled);
  CHECK_FALSE(b.step(ms(5), arm(OperatingState::kDisabled, false, false, true)));  // stale
  RobotState unknown = disabled;  // fresh joints, but no operating_state item yet
  unknown.operating_state_received = false;
  CHECK_FALSE(b.step(ms(8), unknown));
  CHECK(b.step(ms(10), disabled) == StateCommand::kEnable);  // the first look: DISABLED
  CHECK_FALSE(b.step(ms(150), disabled));
  CHECK(b.step(ms(210), disabled) == StateCommand::kEnable);  // the first one was lost
  CHECK_FALSE(b.step(ms(300), disabled));
  CHECK(b.step(ms(410), disabled) == StateCommand::kEnable);
  CHECK_FALSE(b.step(ms(410), arm(OperatingState::kDisabled, false, true)));  // POWERING
  CHECK(b.step(ms(900), arm(OperatingState::kEnabled)) == StateCommand::kHome);
  CHECK_FALSE(b.step(ms(1000), arm(OperatingState::kEnabled)));
  CHECK(b.step(ms(1100), arm(OperatingState::kEnabled)) == StateCommand::kHome);  // lost too
  CHECK_FALSE(b.step(ms(1110), arm(OperatingState::kEnabled, false, true)));      // HOMING
  CHECK(b.active());
  CHECK_FALSE(b.step(ms(3000), arm(OperatingState::kEnabled, true)));
  CHECK(b.done());
  CHECK(b.retries() == 3);
  CHECK_FALSE(b.step(ms(9000), arm(OperatingState::kDisabled)));  // over: nothing more
}

TEST_CASE("ArmBringup on an arm already enabled and homed sends nothing", "[control][bringup]") {
  ArmBringup b;
  b.start(ms(0));
  CHECK_FALSE(b.step(ms(1), arm(OperatingState::kEnabled, true)));
  CHECK(b.done());
  CHECK(b.retries() == 0);
}

TEST_CASE("ArmBringup leaves an arm found in FAULT or PAUSED alone", "[control][bringup]") {
  for (const OperatingState found : {OperatingState::kFault, OperatingState::kPaused}) {
    ArmBringup b(milliseconds(200));
    b.start(ms(0));
    CHECK_FALSE(b.step(ms(10), arm(found)));
    CHECK(b.failed());
    CHECK(b.found_fault());
    CHECK_FALSE(b.step(ms(5000), arm(found)));
  }
  SECTION("but an enable from the operator is repeated until the arm answers") {
    ArmBringup b(milliseconds(200));
    b.start_after_enable(ms(0));
    CHECK_FALSE(b.step(ms(10), arm(OperatingState::kFault)));
    CHECK(b.step(ms(200), arm(OperatingState::kFault)) == StateCommand::kEnable);
    CHECK_FALSE(b.found_fault());
  }
}

TEST_CASE("ArmBringup never recovers from a fault after the arm answered", "[control][bringup]") {
  SECTION("fault while powering") {
    ArmBringup b(milliseconds(200));
    b.start(ms(0));
    CHECK_FALSE(b.step(ms(10), arm(OperatingState::kDisabled, false, true)));
    CHECK_FALSE(b.step(ms(500), arm(OperatingState::kFault)));
    CHECK(b.failed());
    CHECK_FALSE(b.step(ms(5000), arm(OperatingState::kFault)));
  }
  SECTION("fault while homing") {
    ArmBringup b(milliseconds(200));
    b.start(ms(0));
    CHECK(b.step(ms(10), arm(OperatingState::kEnabled)) == StateCommand::kHome);
    CHECK_FALSE(b.step(ms(20), arm(OperatingState::kEnabled, false, true)));
    CHECK_FALSE(b.step(ms(500), arm(OperatingState::kFault)));
    CHECK(b.failed());
  }
  SECTION("homing stopped by a hold is not restarted") {
    ArmBringup b(milliseconds(200));
    b.start(ms(0));
    CHECK(b.step(ms(10), arm(OperatingState::kEnabled)) == StateCommand::kHome);
    CHECK_FALSE(b.step(ms(20), arm(OperatingState::kEnabled, false, true)));
    CHECK_FALSE(b.step(ms(900), arm(OperatingState::kEnabled)));
    CHECK(b.failed());
  }
  SECTION("cancelled by the operator") {
    ArmBringup b(milliseconds(200));
    b.start(ms(0));
    b.cancel();
    CHECK_FALSE(b.step(ms(500), arm(OperatingState::kDisabled)));
    CHECK_FALSE(b.active());
  }
}

}  // namespace needlepick::control
