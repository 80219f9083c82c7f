needlepick_add_test(NAME core_test
  SOURCES frames_test.cc config_test.cc time_test.cc statistics_test.cc
  LIBS needlepick_core LABELS unit)
needlepick_add_test(NAME core_handoff_test
  SOURCES spsc_queue_test.cc latest_value_test.cc
  LIBS needlepick_core LABELS threaded)
