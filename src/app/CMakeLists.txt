add_library(needlepick_app_lib
  calibrate_command.cc
  cli.cc
  kinematics_command.cc
  robot_bringup.cc
  run_command.cc
  system_config.cc)
target_link_libraries(needlepick_app_lib PUBLIC needlepick_kinematics needlepick_calibration needlepick_robot_io)
target_compile_definitions(needlepick_app_lib PRIVATE
  NEEDLEPICK_CONFIG_DIR="${NEEDLEPICK_CONFIG_DIR}")
needlepick_target(needlepick_app_lib)

add_executable(needlepick main.cc)
target_link_libraries(needlepick PRIVATE needlepick_app_lib)
needlepick_target(needlepick)
