needlepick_add_test(NAME app_cli_test
  SOURCES cli_test.cc
  LIBS needlepick_app_lib LABELS unit)
add_dependencies(app_cli_test needlepick)
include(bench.cmake)
include(calibrate_sim.cmake)
needlepick_add_test(NAME app_system_config_test
  SOURCES system_config_test.cc
  LIBS needlepick_app_lib LABELS unit)
# `needlepick render`: its files read back, its ground truth against its images.
needlepick_add_test(NAME app_render_test
  SOURCES render_command_test.cc
  LIBS needlepick_app_lib LABELS unit)
