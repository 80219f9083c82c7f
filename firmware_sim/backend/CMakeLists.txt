# The `sim` RobotIo backend: the simulated arm in process, its judge watching the world's
# workspace boards; registered in robot_io's make_robot_io by register_sim_robot_io().
add_library(needlepick_sim_backend sim_robot_io.cc)
target_include_directories(needlepick_sim_backend PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(needlepick_sim_backend
  PUBLIC needlepick_sim_arm needlepick_sim_world needlepick_robot_io)
needlepick_target(needlepick_sim_backend)
