needlepick_add_test(NAME server_rpc_test
  SOURCES rpc_test.cc
  LIBS needlepick_server LABELS unit)
