# evaluation library: the lock-step runner of the paper's protocol on the simulated
# dVRK, and the report (Markdown, JSON, SVG plots).
add_library(needlepick_evaluation
  fault_injection.cc
  method.cc
  report.cc
  report_markdown.cc
  report_results.cc
  report_svg.cc
  lockstep_trial.cc
  trial_recording.cc
  evaluation.cc)
target_link_libraries(needlepick_evaluation PUBLIC needlepick_control needlepick_robot_io
  needlepick_protocol
  needlepick_sim_render needlepick_sim_backend needlepick_calibration)
needlepick_target(needlepick_evaluation)
