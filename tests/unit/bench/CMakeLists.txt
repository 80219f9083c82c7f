# The tracking benchmark on short sequences (report shape, reproducibility, option validation).
needlepick_add_test(NAME bench_tracking_test
  SOURCES tracking_bench_test.cc
  LIBS needlepick_bench LABELS unit)
# Its parts with logic of their own, on hand-made inputs: the scoring against the truth, the
# occlusion script, the peers' initial boxes.
needlepick_add_test(NAME bench_tracking_parts_test
  SOURCES tracking_score_test.cc occlusion_script_test.cc
  LIBS needlepick_bench LABELS unit)
# `calibrate simulate` (src/bench/simulated_calibration.h) against firmware_sim, with few views.
needlepick_add_test(NAME bench_simulated_calibration_test
  SOURCES simulated_calibration_test.cc
  LIBS needlepick_bench LABELS unit)
