needlepick_add_test(NAME pipeline_test
  SOURCES pipeline_test.cc
  LIBS needlepick_app_lib LABELS threaded SERIAL)
