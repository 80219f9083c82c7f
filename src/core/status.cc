#include "core/status.h"

namespace needlepick {

std::string_view status_slug(StatusCode code) {
  switch (code) {
    case StatusCode::kOk:
      return "ok";
    case StatusCode::kInvalidArgument:
      return "invalid_argument";
    case StatusCode::kUnreachable:
      return "unreachable";
    case StatusCode::kUnsafe:
      return "unsafe";
    case StatusCode::kStale:
      return "stale";
    case StatusCode::kTimeout:
      return "timeout";
    case StatusCode::kUnavailable:
      return "unavailable";
    case StatusCode::kFault:
      return "fault";
    case StatusCode::kInternal:
      return "internal";
    case StatusCode::kFailedPrecondition:
      return "failed_precondition";
  }
  return "internal";
}

}  // namespace needlepick
