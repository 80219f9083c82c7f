# sim backend tests: SimRobotIo over the in-process simulated arm, and its registration in
# make_robot_io.
needlepick_add_test(NAME firmware_sim_backend_test
  SOURCES sim_robot_io_test.cc
  LIBS needlepick_sim_backend LABELS unit)
