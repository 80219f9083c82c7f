find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgproc tracking video videoio)

# Where the executables find the shipped config/ and web/ at run time (data_paths.h). A library
# of its own, depending on nothing, so that firmware_sim's executable finds its data the same way
# without linking the rest of app/.
add_library(needlepick_data_paths data_paths.cc)
target_include_directories(needlepick_data_paths PUBLIC ${CMAKE_SOURCE_DIR}/src)
needlepick_target(needlepick_data_paths)

add_library(needlepick_app_lib
  bench_command.cc
  calibrate_command.cc
  cli.cc
  evaluate_command.cc
  kinematics_command.cc
  render_command.cc
  run_command.cc
  system_config.cc
  track_command.cc)
target_link_libraries(needlepick_app_lib PUBLIC needlepick_kinematics needlepick_calibration needlepick_robot_io
  needlepick_sim_render needlepick_sim_backend needlepick_bench needlepick_evaluation needlepick_server needlepick_data_paths
  ${OpenCV_LIBS})
# OpenCV headers are system headers so that their warnings do not fail our -Werror build.
target_include_directories(needlepick_app_lib SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
needlepick_target(needlepick_app_lib)

add_executable(needlepick main.cc)
target_link_libraries(needlepick PRIVATE needlepick_app_lib)
needlepick_target(needlepick)
