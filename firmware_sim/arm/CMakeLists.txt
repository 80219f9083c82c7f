# The simulated arm: PSM dynamics, PID and state machine, cable error model, safety judge, and
# their config. Depends on core, kinematics and the RobotIo interface only.
add_library(needlepick_sim_arm
  arm_config.cc
  cable_error_model.cc
  judge.cc
  psm_arm.cc
  psm_arm_crtk.cc)
target_include_directories(needlepick_sim_arm PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(needlepick_sim_arm PUBLIC needlepick_robot_io_api needlepick_kinematics)
needlepick_target(needlepick_sim_arm)

# The accuracy check of `firmware_sim accuracy`: the arm in the task's workspace (the world's
# scene config) against the project's registration (calibration), kept out of
# needlepick_sim_arm so that the arm itself depends on core, kinematics and robot_io only.
add_library(needlepick_sim_arm_accuracy arm_accuracy.cc)
target_include_directories(needlepick_sim_arm_accuracy PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(needlepick_sim_arm_accuracy
  PUBLIC needlepick_sim_arm needlepick_sim_world
  PRIVATE needlepick_calibration)
needlepick_target(needlepick_sim_arm_accuracy)
