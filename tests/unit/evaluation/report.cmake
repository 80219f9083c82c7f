# tests of the evaluation report. The report's sources are compiled in directly rather than
# through needlepick_evaluation, so that this test does not depend on the lock-step runner (they
# need only nlohmann_json and core/statistics.h, which needlepick_core carries).
needlepick_add_test(NAME evaluation_report_test
  SOURCES report_test.cc report_results_test.cc report_golden_test.cc
    ${CMAKE_SOURCE_DIR}/src/evaluation/report.cc
    ${CMAKE_SOURCE_DIR}/src/evaluation/report_markdown.cc
    ${CMAKE_SOURCE_DIR}/src/evaluation/report_results.cc
    ${CMAKE_SOURCE_DIR}/src/evaluation/report_svg.cc
  LIBS needlepick_core LABELS unit)
