needlepick_add_test(NAME pipeline_test
  SOURCES pipeline_test.cc
  LIBS needlepick_app_lib needlepick_sim_streamer Boost::headers LABELS threaded SERIAL)
needlepick_add_test(NAME pipeline_camera_test
  SOURCES camera_test.cc
  LIBS needlepick_app_lib LABELS threaded SERIAL)
needlepick_add_test(NAME pipeline_mcap_recorder_test
  SOURCES mcap_recorder_test.cc
  LIBS needlepick_pipeline LABELS threaded)
