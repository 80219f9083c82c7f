# control library: the task state machine, PBVS, stationarity, grasp
# planning, trajectories and the 1 kHz joint control stage. Step objects only: no threads.
add_library(needlepick_control
  task_config.cc
  pbvs.cc
  stationarity.cc
  grasp_planner.cc
  trajectory.cc
  joint_controller.cc
  arm_bringup.cc
  tool_correction.cc
  needle_motion_monitor.cc
  grasp_verifier.cc
  task_controller.cc)
target_link_libraries(needlepick_control PUBLIC needlepick_kinematics needlepick_vision
  needlepick_robot_io_api)
needlepick_target(needlepick_control)
