# sim backend tests: SimRobotIo over the in-process simulated arm.
needlepick_add_test(NAME robot_io_sim_test
  SOURCES sim_robot_io_test.cc
  LIBS needlepick_robot_io LABELS unit)
