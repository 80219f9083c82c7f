#include "firmware_sim/streamer/streamer_config.h"

#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

namespace needlepick::sim_streamer {
namespace {

using nlohmann::json;

std::vector<StreamerConfig::Typed> typed_list(const json& root, const char* key,
                                              const std::string& source) {
  std::vector<StreamerConfig::Typed> out;
  const auto it = root.find(key);
  if (it == root.end()) return out;
  if (!it->is_array()) throw std::runtime_error(source + ": \"" + key + "\" must be an array");
  for (const json& entry : *it) {
    if (!entry.is_object() || !entry.contains("name") || !entry.contains("type") ||
        !entry["name"].is_string() || !entry["type"].is_string()) {
      throw std::runtime_error(source + ": every \"" + key +
                               "\" entry needs a string \"name\" and \"type\"");
    }
    out.push_back({entry["name"].get<std::string>(), entry["type"].get<std::string>()});
  }
  return out;
}

std::vector<std::string> name_list(const json& root, const char* key, const std::string& source) {
  std::vector<std::string> out;
  const auto it = root.find(key);
  if (it == root.end()) return out;
  if (!it->is_array()) throw std::runtime_error(source + ": \"" + key + "\" must be an array");
  for (const json& entry : *it) {
    if (!entry.is_string()) {
      throw std::runtime_error(source + ": \"" + key + "\" must list names (strings)");
    }
    out.push_back(entry.get<std::string>());
  }
  return out;
}

}  // namespace

StreamerConfig parse_streamer_config(std::string_view text, const std::string& source) {
  const json root = json::parse(text.begin(), text.end(), nullptr, /*allow_exceptions=*/false,
                                /*ignore_comments=*/true);
  if (root.is_discarded() || !root.is_object()) {
    throw std::runtime_error(source + ": not a JSON object");
  }
  StreamerConfig cfg;
  const auto ip = root.find("ip");
  const auto port = root.find("port");
  if (ip == root.end() || port == root.end()) {
    // Upstream then never configures its socket and neither sends nor receives.
    throw std::runtime_error(source + ": \"ip\" and \"port\" (the destination) are required");
  }
  if (!ip->is_string()) throw std::runtime_error(source + ": \"ip\" must be a string");
  cfg.ip = ip->get<std::string>();
  std::string port_text;
  if (port->is_string()) {
    port_text = port->get<std::string>();
  } else if (port->is_number_unsigned()) {
    port_text = std::to_string(port->get<unsigned>());
  } else {
    throw std::runtime_error(source + ": \"port\" must be a string such as \"48051\"");
  }
  if (port_text.empty() || port_text.size() > 5 ||
      port_text.find_first_not_of("0123456789") != std::string::npos || std::stoi(port_text) < 1 ||
      std::stoi(port_text) > 65535) {
    throw std::runtime_error(source + ": \"port\" must be 1..65535, got '" + port_text + "'");
  }
  cfg.port = std::stoi(port_text);
  cfg.read_commands = typed_list(root, "read-commands", source);
  if (cfg.read_commands.empty()) cfg.read_commands = typed_list(root, "data", source);
  cfg.void_commands = name_list(root, "void-commands", source);
  cfg.write_commands = typed_list(root, "write-commands", source);
  cfg.write_events = name_list(root, "write-events", source);
  cfg.void_events = name_list(root, "void-events", source);
  return cfg;
}

StreamerConfig load_streamer_config(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error(file.string() + ": cannot be read");
  std::stringstream text;
  text << in.rdbuf();
  return parse_streamer_config(text.str(), file.string());
}

}  // namespace needlepick::sim_streamer
