// Command-line plumbing shared by every subcommand: strict argument parsing, the one-JSON-object
// output contract and error objects with stable codes.
#pragma once

#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core/types.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/status.h"

namespace needlepick::app {

/// A failure a subcommand reports: printed as {"error":{"code":…,"message":…}}.
class CliError : public std::runtime_error {
 public:
  CliError(std::string code, const std::string& message, int exit_code = 1)
      : std::runtime_error(message), code_(std::move(code)), exit_code_(exit_code) {}
  const std::string& code() const { return code_; }
  int exit_code() const { return exit_code_; }

 private:
  std::string code_;
  int exit_code_;
};

/// A usage error (exit code 2) naming the argument at fault.
CliError usage_error(const std::string& message);
/// A failure carrying a Status (exit code 1).
CliError status_error(const Status& status);

/// Parsed `--name value` options and `--flag`s of one subcommand.
class Arguments {
 public:
  /// `options` are the names that take a value, `flags` the ones that do not. Unknown names,
  /// repeated names, stray positional words and missing values are usage errors.
  Arguments(const std::vector<std::string>& args, const std::vector<std::string>& options,
            const std::vector<std::string>& flags = {});

  bool has(const std::string& name) const;
  std::string required(const std::string& name) const;
  std::optional<std::string> optional(const std::string& name) const;

  /// Comma-separated finite numbers; `count` 0 accepts any count.
  std::vector<double> numbers(const std::string& name, std::size_t count) const;
  /// An integer in [min, max].
  long long integer(const std::string& name, long long fallback, long long min,
                    long long max) const;

 private:
  std::map<std::string, std::string> values_;
};

/// Parses a comma-separated list of finite numbers, naming `what` in errors.
std::vector<double> parse_number_list(const std::string& text, const std::string& what);
/// Parses an image size written WIDTHxHEIGHT (e.g. 640x480, pixels); a usage error naming
/// `what` otherwise. Does not check the range.
cv::Size parse_resolution(const std::string& text, const std::string& what);

using Handler = std::function<nlohmann::json(const std::vector<std::string>& args)>;

struct Subcommand {
  std::string path;  // e.g. "kinematics fk"
  std::string usage;
  std::string summary;
  Handler handler;
};

/// Runs the subcommand named by the leading words of `args`; prints exactly one JSON object on
/// stdout and returns the exit code.
int dispatch(const std::vector<Subcommand>& commands, const std::vector<std::string>& args);

}  // namespace needlepick::app
