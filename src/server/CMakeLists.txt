# server library (issue 7): HTTP + WebSocket (JSON-RPC and Foxglove) on one port, Boost.Beast.
add_library(needlepick_server
  foxglove_messages.cc
  foxglove_protocol.cc
  rpc.cc
  server.cc
  telemetry_json.cc)
target_link_libraries(needlepick_server PUBLIC needlepick_pipeline Boost::headers
  nlohmann_json::nlohmann_json)
needlepick_target(needlepick_server)
