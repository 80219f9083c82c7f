# The RobotIo interface and CRTK names; firmware_sim builds on this library only.
add_library(needlepick_robot_io_api
  robot_io.cc
  crtk_json.cc)
target_link_libraries(needlepick_robot_io_api PUBLIC needlepick_core)
needlepick_target(needlepick_robot_io_api)

# The backends and the factory that picks one from config.
add_library(needlepick_robot_io
  dvrk_link.cc
  dvrk_robot_io.cc
  sim_robot_io.cc
  robot_io_config.cc
  robot_io_factory.cc)
target_link_libraries(needlepick_robot_io
  PUBLIC needlepick_robot_io_api needlepick_kinematics needlepick_firmware_sim
  PRIVATE Boost::headers)
needlepick_target(needlepick_robot_io)
