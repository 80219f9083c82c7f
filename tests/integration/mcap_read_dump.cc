// Prints what record::McapReader reads from an MCAP file, for mcap_interop_test.mjs to compare
// with what Foxglove's writer (npm @mcap/core) was given. One JSON line with the file's header,
// schemas and channels, then one line per message in the order the reader yields them, data in
// hex:
//   {"has_summary":B,"truncation":S,"profile":S,"library":S,"schemas":[...],"channels":[...]}
//   {"channel":N,"sequence":N,"log_time":"N","publish_time":"N","data":"HEX"}
// Times are strings: JSON numbers would lose nanoseconds. Exit 1 with {"error": MESSAGE} when
// the reader refuses the file, 2 on bad usage.
//   mcap_read_dump FILE.mcap [--ignore-summary]
#include <cstdio>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>

#include "record/mcap_reader.h"

using needlepick::record::McapMessage;
using needlepick::record::McapReader;

int main(int argc, char** argv) {
  if (argc < 2 || argc > 3 || (argc == 3 && std::string(argv[2]) != "--ignore-summary")) {
    std::cerr << "usage: mcap_read_dump FILE.mcap [--ignore-summary]\n";
    return 2;
  }
  needlepick::record::McapReaderOptions options;
  options.ignore_summary = argc == 3;
  auto opened = McapReader::open(argv[1], options);
  if (!opened) {
    std::cout << nlohmann::json{{"error", opened.status().message()}}.dump() << "\n";
    return 1;
  }
  McapReader& reader = **opened;
  nlohmann::json head = {
      {"has_summary", reader.has_summary()}, {"truncation", reader.truncation()},
      {"profile", reader.profile()},         {"library", reader.library()},
      {"schemas", nlohmann::json::array()},  {"channels", nlohmann::json::array()}};
  for (const auto& [id, s] : reader.schemas()) {
    head["schemas"].push_back(
        {{"id", id}, {"name", s.name}, {"encoding", s.encoding}, {"data", s.data}});
  }
  for (const auto& [id, c] : reader.channels()) {
    head["channels"].push_back({{"id", id},
                                {"schema_id", c.schema_id},
                                {"topic", c.topic},
                                {"message_encoding", c.message_encoding},
                                {"metadata", c.metadata}});
  }
  std::cout << head.dump() << "\n";
  static const char* const kHex = "0123456789abcdef";
  for (;;) {
    auto m = reader.next();
    if (!m) {
      std::cout << nlohmann::json{{"error", m.status().message()}}.dump() << "\n";
      return 1;
    }
    if (!m->has_value()) break;
    const McapMessage& message = **m;
    std::string hex;
    hex.reserve(message.data.size() * 2);
    for (const unsigned char c : message.data) {
      hex += kHex[c >> 4];
      hex += kHex[c & 15];
    }
    std::cout << nlohmann::json{{"channel", message.channel_id},
                                {"sequence", message.sequence},
                                {"log_time", std::to_string(message.log_time_ns)},
                                {"publish_time", std::to_string(message.publish_time_ns)},
                                {"data", hex}}
                     .dump()
              << "\n";
  }
  return 0;
}
