// Status values for code that must not throw (loops, the real-time thread) and a small
// `Result<T>` that carries either a value or a Status. Exceptions are kept for configuration
// and start-up, where they name the file and field at fault.
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <variant>

namespace needlepick {

enum class StatusCode {
  kOk,
  kInvalidArgument,  // malformed or out-of-range input
  kUnreachable,      // a pose the arm cannot reach within its limits
  kUnsafe,           // refused by a safety rule (RCM distance, limits, stale data)
  kStale,            // data older than allowed
  kTimeout,
  kUnavailable,  // the peer (robot, camera) is not there
  kFault,        // the robot or a stage is in FAULT
  kInternal,
  kFailedPrecondition,  // not allowed in the current state (e.g. start while running)
};

/// Stable lower-case slug of a code, used in CLI and API error objects.
std::string_view status_slug(StatusCode code);

class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {}
  static Status ok() { return {}; }

  bool is_ok() const { return code_ == StatusCode::kOk; }
  explicit operator bool() const { return is_ok(); }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
};

/// Either a value or a non-OK status.
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : data_(std::move(value)) {}         // NOLINT: implicit by design
  Result(Status status) : data_(std::move(status)) {}  // NOLINT: implicit by design

  bool is_ok() const { return std::holds_alternative<T>(data_); }
  explicit operator bool() const { return is_ok(); }
  const T& value() const& { return std::get<T>(data_); }
  T& value() & { return std::get<T>(data_); }
  T&& value() && { return std::get<T>(std::move(data_)); }
  const T* operator->() const { return &std::get<T>(data_); }
  const T& operator*() const { return std::get<T>(data_); }
  /// The error; an OK status when there is a value.
  Status status() const { return is_ok() ? Status::ok() : std::get<Status>(data_); }

 private:
  std::variant<T, Status> data_;
};

}  // namespace needlepick
