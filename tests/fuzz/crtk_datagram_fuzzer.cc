// Fuzz target: the sawSocketStreamer datagram decoders (robot_io/crtk_json.h), fed from UDP —
// decode_robot_item on the client side (dvrk backend), decode_command on the robot side
// (firmware_sim's streamer). Every input goes to both. Checks the promises of the header for
// what decodes (finite values, proper rotations, timestamps in range, datagrams < 1023 bytes)
// and that the codec is stable: a decoded item encodes (unless the encoding is too long for a
// datagram), the encoding decodes, and encoding that again gives the same bytes.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <variant>

#include "fuzz_check.h"
#include "robot_io/crtk_json.h"

namespace {

using namespace needlepick;
using namespace needlepick::crtk_json;

bool stamp_in_range(Timestamp t) {
  return t.count() >= 0 && t.count() <= std::llround(kMaxTimestamp_s * 1e9);
}

struct ItemInvariants {
  void operator()(const JointStateItem& i) const {
    NEEDLEPICK_FUZZ_CHECK(i.value.position.all_finite() && i.value.velocity.all_finite() &&
                          i.value.effort.all_finite());
    NEEDLEPICK_FUZZ_CHECK(stamp_in_range(i.value.stamp));
    NEEDLEPICK_FUZZ_CHECK(i.joint_count >= 1 &&
                          i.joint_count <= static_cast<int>(kMaxStreamedJoints));
    // A tool of another joint count is never a valid six-joint state.
    NEEDLEPICK_FUZZ_CHECK(i.joint_count == kPsmJointCount || !i.value.valid);
  }
  void operator()(const CartesianItem& i) const {
    NEEDLEPICK_FUZZ_CHECK(i.value.X_RK.matrix().allFinite());
    NEEDLEPICK_FUZZ_CHECK(is_rotation(i.value.X_RK.linear(), kRotationTolerance));
    NEEDLEPICK_FUZZ_CHECK(stamp_in_range(i.value.stamp));
  }
  void operator()(const JawItem& i) const {
    NEEDLEPICK_FUZZ_CHECK(std::isfinite(i.value.position_rad) &&
                          std::isfinite(i.value.velocity_rad_s) &&
                          std::isfinite(i.value.effort_nm));
    NEEDLEPICK_FUZZ_CHECK(stamp_in_range(i.value.stamp));
  }
  void operator()(const OperatingStateItem& i) const {
    NEEDLEPICK_FUZZ_CHECK(!i.stamp || stamp_in_range(*i.stamp));
  }
};

struct CommandInvariants {
  void operator()(const ServoJp& c) const { NEEDLEPICK_FUZZ_CHECK(c.goal.all_finite()); }
  void operator()(const MoveJp& c) const { NEEDLEPICK_FUZZ_CHECK(c.goal.all_finite()); }
  void operator()(const JawServoJp& c) const { NEEDLEPICK_FUZZ_CHECK(std::isfinite(c.goal_rad)); }
  void operator()(const Hold&) const {}
  void operator()(const StateCommandItem&) const {}
  void operator()(const SystemCommand&) const {}
};

// An encoder may refuse a decoded value only because its encoding is too long for a datagram
// (the input can be shorter than what we write: fewer digits, no "Name").
bool only_too_long(const Status& s) {
  return s.code() == StatusCode::kInvalidArgument &&
         s.message().find("exceeds") != std::string::npos;
}

template <typename Decoded, typename Encode, typename Decode>
void check_round_trip(const Decoded& decoded, Encode encode, Decode decode) {
  const Result<std::string> first = encode(decoded);
  if (!first) {
    NEEDLEPICK_FUZZ_CHECK(only_too_long(first.status()));
    return;
  }
  NEEDLEPICK_FUZZ_CHECK(first->size() <= kMaxDatagramBytes);
  const auto again = decode(*first);
  NEEDLEPICK_FUZZ_CHECK(again.is_ok());
  NEEDLEPICK_FUZZ_CHECK(again->index() == decoded.index());
  const Result<std::string> second = encode(*again);
  NEEDLEPICK_FUZZ_CHECK(second.is_ok());
  NEEDLEPICK_FUZZ_CHECK(*second == *first);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view datagram(reinterpret_cast<const char*>(data), size);

  const Result<RobotItem> item = decode_robot_item(datagram);
  if (item) {
    NEEDLEPICK_FUZZ_CHECK(size <= kMaxDatagramBytes);
    std::visit(ItemInvariants{}, *item);
    check_round_trip(*item, encode_robot_item, decode_robot_item);
  } else {
    NEEDLEPICK_FUZZ_CHECK(!item.status().message().empty());
  }

  const Result<CommandItem> command = decode_command(datagram);
  if (command) {
    NEEDLEPICK_FUZZ_CHECK(size <= kMaxDatagramBytes);
    std::visit(CommandInvariants{}, *command);
    check_round_trip(*command, encode_command, decode_command);
  } else {
    NEEDLEPICK_FUZZ_CHECK(!command.status().message().empty());
  }
  return 0;
}
