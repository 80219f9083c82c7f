# The tracking benchmark's logic (src/app/bench_tracking.h), on short sequences.
needlepick_add_test(NAME app_bench_test
  SOURCES bench_tracking_test.cc
  LIBS needlepick_app_lib LABELS unit)
