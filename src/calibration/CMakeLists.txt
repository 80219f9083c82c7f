find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
add_library(needlepick_calibration
  absolute_orientation.cc
  stereo_calibration.cc
  transform_file.cc
  workspace_calibration.cc)
target_include_directories(needlepick_calibration PUBLIC ${CMAKE_SOURCE_DIR}/src)
target_include_directories(needlepick_calibration SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(needlepick_calibration PUBLIC needlepick_core needlepick_vision ${OpenCV_LIBS})
needlepick_target(needlepick_calibration)
