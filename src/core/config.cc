#include "core/config.h"

#include <cmath>
#include <cstdint>
#include <fstream>
#include <sstream>

namespace needlepick {
namespace {

const nlohmann::json& empty_object() {
  static const nlohmann::json kEmpty = nlohmann::json::object();
  return kEmpty;
}

std::string type_name(const nlohmann::json& j) { return j.type_name(); }

std::string escape_pointer_token(std::string_view key) {
  std::string out;
  for (char c : key) {
    if (c == '~') {
      out += "~0";
    } else if (c == '/') {
      out += "~1";
    } else {
      out += c;
    }
  }
  return out;
}

std::string format_range(double min, double max) {
  std::ostringstream s;
  s << "[" << min << ", " << max << "]";
  return s.str();
}

}  // namespace

ConfigError::ConfigError(std::string file, std::string field, const std::string& problem)
    : std::runtime_error(file + (field.empty() ? "" : ": field '" + field + "'") + ": " + problem),
      file_(std::move(file)),
      field_(std::move(field)) {}

nlohmann::json load_json_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ConfigError(path.string(), "", "cannot open file");
  std::ostringstream text;
  text << in.rdbuf();
  return parse_json_text(text.str(), path.string());
}

nlohmann::json parse_json_text(std::string_view text, const std::string& file) {
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    throw ConfigError(file, "", "invalid JSON at byte " + std::to_string(e.byte) + ": " + e.what());
  } catch (const nlohmann::json::exception& e) {
    // The parser reports a number that overflows a double (1e999) as out_of_range, not as a
    // parse_error.
    throw ConfigError(file, "", std::string("invalid JSON: ") + e.what());
  }
}

ConfigReader::ConfigReader(const nlohmann::json& node, std::string file, std::string pointer)
    : node_(node), file_(std::move(file)), pointer_(std::move(pointer)) {
  if (!node_.is_object()) {
    throw ConfigError(file_, pointer_.empty() ? "/" : pointer_,
                      "expected an object, got " + type_name(node_));
  }
}

std::string ConfigReader::pointer_of(std::string_view key) const {
  return pointer_ + "/" + escape_pointer_token(key);
}

void ConfigReader::fail(std::string_view key, const std::string& problem) const {
  throw ConfigError(file_, pointer_of(key), problem);
}

const nlohmann::json* ConfigReader::find(std::string_view key) {
  const auto it = node_.find(std::string(key));
  if (it == node_.end()) return nullptr;
  read_.emplace(key);
  return &*it;
}

const nlohmann::json& ConfigReader::at(std::string_view key) {
  const nlohmann::json* j = find(key);
  if (j == nullptr) fail(key, "missing required field");
  return *j;
}

bool ConfigReader::has(std::string_view key) const { return node_.contains(std::string(key)); }

void ConfigReader::check_header(std::string_view schema_name, int version) {
  const std::string schema = string("$schema");
  if (schema.size() < schema_name.size() ||
      schema.compare(schema.size() - schema_name.size(), schema_name.size(), schema_name) != 0) {
    fail("$schema",
         "expected a schema ending in '" + std::string(schema_name) + "', got '" + schema + "'");
  }
  const int found = integer("version", 0, std::numeric_limits<int>::max());
  if (found != version) {
    fail("version", "unsupported version " + std::to_string(found) + " (this build reads " +
                        std::to_string(version) + ")");
  }
}

double ConfigReader::number(std::string_view key, double min, double max) {
  const nlohmann::json& j = at(key);
  if (!j.is_number()) fail(key, "expected a number, got " + type_name(j));
  const double v = j.get<double>();
  if (!std::isfinite(v)) fail(key, "must be finite");
  if (v < min || v > max) {
    std::ostringstream s;
    s << "value " << v << " is outside " << format_range(min, max);
    fail(key, s.str());
  }
  return v;
}

double ConfigReader::number(std::string_view key, double fallback, double min, double max) {
  return has(key) ? number(key, min, max) : fallback;
}

int ConfigReader::integer(std::string_view key, int min, int max) {
  const nlohmann::json& j = at(key);
  if (!j.is_number_integer()) fail(key, "expected an integer, got " + type_name(j));
  // Integers above INT64_MAX are stored unsigned, and reading one as long long would wrap it
  // (18446744073709551615 into -1), possibly into range.
  if (j.is_number_unsigned() &&
      (max < 0 || j.get<std::uint64_t>() > static_cast<std::uint64_t>(max))) {
    fail(key, "value " + j.dump() + " is outside [" + std::to_string(min) + ", " +
                  std::to_string(max) + "]");
  }
  const auto v = j.get<long long>();
  if (v < min || v > max) {
    fail(key, "value " + std::to_string(v) + " is outside [" + std::to_string(min) + ", " +
                  std::to_string(max) + "]");
  }
  return static_cast<int>(v);
}

int ConfigReader::integer(std::string_view key, int fallback, int min, int max) {
  return has(key) ? integer(key, min, max) : fallback;
}

bool ConfigReader::boolean(std::string_view key) {
  const nlohmann::json& j = at(key);
  if (!j.is_boolean()) fail(key, "expected true or false, got " + type_name(j));
  return j.get<bool>();
}

bool ConfigReader::boolean(std::string_view key, bool fallback) {
  return has(key) ? boolean(key) : fallback;
}

std::string ConfigReader::string(std::string_view key) {
  const nlohmann::json& j = at(key);
  if (!j.is_string()) fail(key, "expected a string, got " + type_name(j));
  return j.get<std::string>();
}

std::string ConfigReader::string(std::string_view key, const std::string& fallback) {
  return has(key) ? string(key) : fallback;
}

std::string ConfigReader::choice(std::string_view key, const std::vector<std::string>& choices,
                                 std::optional<std::string> fallback) {
  if (!has(key) && fallback) return *fallback;
  const std::string v = string(key);
  for (const std::string& c : choices) {
    if (c == v) return v;
  }
  std::string list;
  for (const std::string& c : choices) list += (list.empty() ? "" : ", ") + c;
  fail(key, "'" + v + "' is not one of: " + list);
}

std::vector<double> ConfigReader::numbers(std::string_view key, std::size_t count) {
  const nlohmann::json& j = at(key);
  if (!j.is_array()) fail(key, "expected an array of numbers, got " + type_name(j));
  if (count != 0 && j.size() != count) {
    fail(key, "expected " + std::to_string(count) + " numbers, got " + std::to_string(j.size()));
  }
  std::vector<double> out;
  out.reserve(j.size());
  for (std::size_t i = 0; i < j.size(); ++i) {
    const nlohmann::json& e = j[i];
    const std::string element = pointer_of(key) + "/" + std::to_string(i);
    if (!e.is_number()) throw ConfigError(file_, element, "expected a number, got " + type_name(e));
    const double v = e.get<double>();
    if (!std::isfinite(v)) throw ConfigError(file_, element, "must be finite");
    out.push_back(v);
  }
  return out;
}

std::vector<std::string> ConfigReader::strings(std::string_view key,
                                               std::vector<std::string> fallback) {
  if (!has(key)) return fallback;
  const nlohmann::json& j = at(key);
  if (!j.is_array()) fail(key, "expected an array of strings, got " + type_name(j));
  std::vector<std::string> out;
  out.reserve(j.size());
  for (std::size_t i = 0; i < j.size(); ++i) {
    const nlohmann::json& e = j[i];
    if (!e.is_string()) {
      throw ConfigError(file_, pointer_of(key) + "/" + std::to_string(i),
                        "expected a string, got " + type_name(e));
    }
    out.push_back(e.get<std::string>());
  }
  return out;
}

ConfigReader ConfigReader::object(std::string_view key) {
  const nlohmann::json& j = at(key);
  if (!j.is_object()) fail(key, "expected an object, got " + type_name(j));
  return ConfigReader(j, file_, pointer_of(key));
}

ConfigReader ConfigReader::optional_object(std::string_view key) {
  if (!has(key)) return ConfigReader(empty_object(), file_, pointer_of(key));
  return object(key);
}

std::vector<ConfigReader> ConfigReader::objects(std::string_view key, std::size_t count) {
  const nlohmann::json& j = at(key);
  if (!j.is_array()) fail(key, "expected an array of objects, got " + type_name(j));
  if (count != 0 && j.size() != count) {
    fail(key, "expected " + std::to_string(count) + " entries, got " + std::to_string(j.size()));
  }
  std::vector<ConfigReader> out;
  out.reserve(j.size());
  for (std::size_t i = 0; i < j.size(); ++i) {
    out.emplace_back(j[i], file_, pointer_of(key) + "/" + std::to_string(i));
  }
  return out;
}

void ConfigReader::finish() const {
  for (auto it = node_.begin(); it != node_.end(); ++it) {
    if (read_.find(it.key()) == read_.end()) {
      throw ConfigError(file_, pointer_of(it.key()), "unknown field");
    }
  }
}

}  // namespace needlepick
