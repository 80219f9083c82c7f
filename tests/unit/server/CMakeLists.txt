needlepick_add_test(NAME server_rpc_test
  SOURCES rpc_test.cc
  LIBS needlepick_server LABELS unit)
needlepick_add_test(NAME server_foxglove_protocol_test
  SOURCES foxglove_protocol_test.cc foxglove_messages_test.cc
  LIBS needlepick_server LABELS unit)
