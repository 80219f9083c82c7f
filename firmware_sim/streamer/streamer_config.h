// A sawSocketStreamer configuration file (upstream's JSON), as UdpStreamer serves it.
#pragma once

#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace needlepick::sim_streamer {

/// One sawSocketStreamer configuration file, in upstream's format.
struct StreamerConfig {
  struct Typed {
    std::string name;
    std::string type;
  };
  /// Destination of the stream ("ip", "port"; upstream writes the port as a string).
  std::string ip;
  int port = 0;
  std::vector<Typed> read_commands;
  std::vector<std::string> void_commands;
  std::vector<Typed> write_commands;
  std::vector<std::string> write_events;
  std::vector<std::string> void_events;
};

/// Parses upstream's streamer JSON (C-style comments allowed, as in upstream's files; the
/// deprecated "data" key is read as "read-commands"). Throws std::runtime_error naming the file
/// and the field.
StreamerConfig parse_streamer_config(std::string_view text, const std::string& source);
StreamerConfig load_streamer_config(const std::filesystem::path& file);

}  // namespace needlepick::sim_streamer
