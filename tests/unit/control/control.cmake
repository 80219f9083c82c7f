# control unit tests
needlepick_add_test(NAME control_test
  SOURCES pbvs_trajectory_test.cc task_test.cc arm_bringup_test.cc joint_controller_test.cc
    tool_correction_test.cc needle_motion_monitor_test.cc grasp_verifier_test.cc
  LIBS needlepick_control LABELS unit)
