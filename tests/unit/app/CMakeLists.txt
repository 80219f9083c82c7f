needlepick_add_test(NAME app_cli_test
  SOURCES cli_test.cc
  LIBS needlepick_app_lib LABELS unit)
add_dependencies(app_cli_test needlepick)
# `bench tracking`'s arguments (the benchmark itself: tests/unit/bench/).
needlepick_add_test(NAME app_bench_command_test
  SOURCES bench_command_test.cc
  LIBS needlepick_app_lib LABELS unit)
needlepick_add_test(NAME app_system_config_test
  SOURCES system_config_test.cc
  LIBS needlepick_app_lib LABELS unit)
# `needlepick render`: its files read back, its ground truth against its images.
needlepick_add_test(NAME app_render_test
  SOURCES render_command_test.cc
  LIBS needlepick_app_lib LABELS unit)
# Where the executables find config/ and web/: NEEDLEPICK_DATA_DIR, else beside the executable.
needlepick_add_test(NAME app_data_paths_test
  SOURCES data_paths_test.cc
  LIBS needlepick_data_paths LABELS unit)
