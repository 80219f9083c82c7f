# bench library: measurements of one stage against firmware_sim, where the truth is known, that
# report figures rather than verdicts: the tracking benchmark (our perception beside OpenCV's
# CSRT and KCF on rendered sequences with scripted occlusions) and the simulated calibration
# procedure. Neither the stages (vision/, calibration/ must not depend on firmware_sim) nor the
# closed-loop evaluation (evaluation/) is the place for them; app/ only parses their arguments
# and prints their reports.
find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgcodecs imgproc tracking video)

add_library(needlepick_bench
  occlusion_script.cc
  peer_tracker.cc
  simulated_calibration.cc
  tracking_bench.cc
  tracking_score.cc)
target_include_directories(needlepick_bench PUBLIC ${CMAKE_SOURCE_DIR}/src)
target_link_libraries(needlepick_bench PUBLIC needlepick_kinematics needlepick_vision
  needlepick_calibration needlepick_robot_io needlepick_sim_arm needlepick_sim_render needlepick_data_paths
  ${OpenCV_LIBS})
# OpenCV headers are system headers so that their warnings do not fail our -Werror build.
target_include_directories(needlepick_bench SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
needlepick_target(needlepick_bench)
