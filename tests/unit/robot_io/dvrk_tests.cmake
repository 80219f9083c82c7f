# dvrk backend and codec tests: the CRTK JSON codec (round trips, hostile input), the UDP client
# against an in-test fake sawSocketStreamer, and the firmware_sim streamer emulation in process.
# Boost's imported targets are directory-scoped; find it again here for the test's UDP peers.
needlepick_add_test(NAME robot_io_dvrk_test
  SOURCES crtk_json_test.cc dvrk_robot_io_test.cc udp_streamer_test.cc
  LIBS needlepick_sim_streamer needlepick_sim_backend needlepick_control Boost::headers LABELS unit)
