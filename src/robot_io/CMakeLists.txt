# The RobotIo interface and CRTK names; the simulated arm and the streamer build on this
# library only.
add_library(needlepick_robot_io_api
  robot_io.cc
  crtk_json.cc)
target_link_libraries(needlepick_robot_io_api PUBLIC needlepick_core)
needlepick_target(needlepick_robot_io_api)

# The dvrk backend and the factory that picks a backend from config (the simulation registers
# its `sim` backend there; robot_io never depends on it).
add_library(needlepick_robot_io
  dvrk_link.cc
  dvrk_robot_io.cc
  robot_io_config.cc
  robot_io_factory.cc)
target_link_libraries(needlepick_robot_io
  PUBLIC needlepick_robot_io_api needlepick_kinematics
  PRIVATE Boost::headers)
needlepick_target(needlepick_robot_io)
