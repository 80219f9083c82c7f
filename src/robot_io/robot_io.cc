#include "robot_io/robot_io.h"

#include <array>
#include <utility>

namespace needlepick {
namespace {

constexpr std::array<std::pair<OperatingState, std::string_view>, 5> kStates{{
    {OperatingState::kUndefined, "UNDEFINED"},
    {OperatingState::kDisabled, "DISABLED"},
    {OperatingState::kEnabled, "ENABLED"},
    {OperatingState::kPaused, "PAUSED"},
    {OperatingState::kFault, "FAULT"},
}};

constexpr std::array<std::pair<StateCommand, std::string_view>, 6> kCommands{{
    {StateCommand::kEnable, "enable"},
    {StateCommand::kDisable, "disable"},
    {StateCommand::kHome, "home"},
    {StateCommand::kUnhome, "unhome"},
    {StateCommand::kPause, "pause"},
    {StateCommand::kResume, "resume"},
}};

}  // namespace

std::string_view operating_state_name(OperatingState s) {
  for (const auto& [state, name] : kStates) {
    if (state == s) return name;
  }
  return "FAULT";
}

Result<OperatingState> parse_operating_state(std::string_view name) {
  for (const auto& [state, n] : kStates) {
    if (n == name) return state;
  }
  return Status{StatusCode::kInvalidArgument,
                "unknown operating state '" + std::string(name) + "'"};
}

std::string_view state_command_name(StateCommand c) {
  for (const auto& [command, name] : kCommands) {
    if (command == c) return name;
  }
  return "disable";
}

Result<StateCommand> parse_state_command(std::string_view name) {
  for (const auto& [command, n] : kCommands) {
    if (n == name) return command;
  }
  return Status{StatusCode::kInvalidArgument, "unknown state command '" + std::string(name) + "'"};
}

}  // namespace needlepick
