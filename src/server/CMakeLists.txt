# The server's protocols and messages: JSON-RPC and Foxglove decoding, and pure builders from
# the pipeline's snapshots to JSON (the Foxglove schemas, the status object). No sockets: used by
# the server and by the evaluation's recordings, unit-tested and fuzzed directly.
add_library(needlepick_protocol
  foxglove_channels.cc
  foxglove_messages.cc
  foxglove_protocol.cc
  rpc.cc
  telemetry_json.cc)
target_link_libraries(needlepick_protocol PUBLIC needlepick_pipeline nlohmann_json::nlohmann_json)
needlepick_target(needlepick_protocol)

# server library: HTTP + WebSocket (JSON-RPC and Foxglove) on one port, Boost.Beast.
add_library(needlepick_server
  broadcaster.cc
  foxglove_session.cc
  http_session.cc
  rpc_session.cc
  server.cc
  ws_session.cc)
target_link_libraries(needlepick_server PUBLIC needlepick_protocol needlepick_pipeline
  Boost::headers nlohmann_json::nlohmann_json)
needlepick_target(needlepick_server)
