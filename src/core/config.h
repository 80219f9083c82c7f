// Typed, strict loading of the JSON configuration files under config/. Each stage declares a
// config struct and reads it through a ConfigReader, which checks type and range of every field
// and rejects unknown fields, so a typo never silently falls back to a default. Every error is a
// ConfigError naming the file and the field (as a JSON pointer, e.g. /joints/2/lower).
#pragma once

#include <array>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace needlepick {

class ConfigError : public std::runtime_error {
 public:
  ConfigError(std::string file, std::string field, const std::string& problem);
  const std::string& file() const { return file_; }
  /// JSON pointer of the offending field; empty for whole-file problems.
  const std::string& field() const { return field_; }

 private:
  std::string file_;
  std::string field_;
};

/// Reads and parses a JSON file; a missing file or a syntax error is a ConfigError.
nlohmann::json load_json_file(const std::filesystem::path& path);
/// Parses the text of a JSON config file; a syntax error or a number no double holds (1e999) is
/// a ConfigError naming `file`. Never throws anything else.
nlohmann::json parse_json_text(std::string_view text, const std::string& file);

/// Cursor over one JSON object of a config file.
class ConfigReader {
 public:
  static constexpr double kInf = std::numeric_limits<double>::infinity();

  /// `node` must be an object; `pointer` is its JSON pointer within `file` ("" for the root).
  ConfigReader(const nlohmann::json& node, std::string file, std::string pointer = "");

  /// Checks the root header: "$schema" must end with `schema_name` and "version" must equal
  /// `version`. Both fields are then marked as read.
  void check_header(std::string_view schema_name, int version);

  bool has(std::string_view key) const;

  double number(std::string_view key, double min = -kInf, double max = kInf);
  double number(std::string_view key, double fallback, double min, double max);
  int integer(std::string_view key, int min, int max);
  int integer(std::string_view key, int fallback, int min, int max);
  bool boolean(std::string_view key);
  bool boolean(std::string_view key, bool fallback);
  std::string string(std::string_view key);
  std::string string(std::string_view key, const std::string& fallback);
  /// A string that must be one of `choices`.
  std::string choice(std::string_view key, const std::vector<std::string>& choices,
                     std::optional<std::string> fallback = std::nullopt);
  /// An array of exactly `count` finite numbers (any count when `count` is 0).
  std::vector<double> numbers(std::string_view key, std::size_t count = 0);
  /// An array of strings; `fallback` when the key is absent.
  std::vector<std::string> strings(std::string_view key, std::vector<std::string> fallback);
  template <std::size_t N>
  std::array<double, N> fixed_numbers(std::string_view key) {
    const std::vector<double> v = numbers(key, N);
    std::array<double, N> out{};
    for (std::size_t i = 0; i < N; ++i) out[i] = v[i];
    return out;
  }

  /// A required nested object.
  ConfigReader object(std::string_view key);
  /// A nested object that may be absent (then an empty one is read, so defaults apply).
  ConfigReader optional_object(std::string_view key);
  /// A required array of objects, with `count` elements unless `count` is 0.
  std::vector<ConfigReader> objects(std::string_view key, std::size_t count = 0);

  /// Throws for any field of this object that no accessor read.
  void finish() const;

  /// Throws a ConfigError for `key` of this object.
  [[noreturn]] void fail(std::string_view key, const std::string& problem) const;
  const std::string& file() const { return file_; }
  std::string pointer_of(std::string_view key) const;

 private:
  const nlohmann::json& at(std::string_view key);
  const nlohmann::json* find(std::string_view key);

  const nlohmann::json& node_;
  std::string file_;
  std::string pointer_;
  std::set<std::string, std::less<>> read_;
};

}  // namespace needlepick
