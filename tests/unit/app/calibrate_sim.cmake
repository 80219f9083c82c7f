# `calibrate simulate` (src/app/calibrate_simulate.h) against firmware_sim, with few views.
needlepick_add_test(NAME app_calibrate_simulate_test
  SOURCES calibrate_simulate_test.cc
  LIBS needlepick_app_lib LABELS unit)
