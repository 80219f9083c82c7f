# tests of the evaluation report (owner: report helper). The report source is compiled in
# directly rather than through needlepick_evaluation, so that this test does not depend on the
# lock-step runner (report.cc needs only nlohmann_json, which needlepick_core carries).
needlepick_add_test(NAME evaluation_report_test
  SOURCES report_test.cc ${CMAKE_SOURCE_DIR}/src/evaluation/report.cc
  LIBS needlepick_core LABELS unit)
