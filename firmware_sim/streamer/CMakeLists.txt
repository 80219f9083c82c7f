# The sawSocketStreamer emulation (needlepick_sim_streamer: any RobotIo behind the dVRK's UDP
# protocol) and the firmware_sim executable (the sim backend behind it).
add_library(needlepick_sim_streamer streamer_config.cc udp_streamer.cc)
target_include_directories(needlepick_sim_streamer PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(needlepick_sim_streamer
  PUBLIC needlepick_robot_io_api
  PRIVATE Boost::headers)
needlepick_target(needlepick_sim_streamer)

add_executable(firmware_sim main.cc)
# The executable, like needlepick, finds the shipped config with app/data_paths (a library that
# depends on nothing); the firmware_sim libraries take every path as an argument.
target_link_libraries(firmware_sim PRIVATE needlepick_sim_streamer needlepick_sim_backend
  needlepick_sim_arm_accuracy needlepick_data_paths)
needlepick_target(firmware_sim)
