# Streamer emulation and the firmware_sim executable.

add_library(needlepick_firmware_streamer udp_streamer.cc)
target_include_directories(needlepick_firmware_streamer PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(needlepick_firmware_streamer
  PUBLIC needlepick_robot_io
  PRIVATE Boost::headers)
needlepick_target(needlepick_firmware_streamer)

add_executable(firmware_sim main.cc)
# The executable, like needlepick, finds the shipped config with app/data_paths (a library that
# depends on nothing); the firmware_sim libraries take every path as an argument.
target_link_libraries(firmware_sim PRIVATE needlepick_firmware_streamer needlepick_data_paths)
needlepick_target(firmware_sim)
