# vision library: stereo rig, stereo sources, marker detection and tracking, triangulation,
# needle pose estimation, and the Perception step that chains them.
find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgproc calib3d videoio imgcodecs video)

add_library(needlepick_vision
  frame_check.cc
  image_pose_fit.cc
  image_sequence_stereo_source.cc
  marker_detector.cc
  mcap_stereo_source.cc
  marker_identifier.cc
  marker_track.cc
  marker_tracker.cc
  marker_tracker_config.cc
  needle_estimator.cc
  needle_model.cc
  perception.cc
  reacquisition.cc
  stereo_resync.cc
  stereo_matcher.cc
  stereo_rig.cc
  stereo_source.cc
  tool_marker_observer.cc
  triangulator.cc
  video_stereo_source.cc
  vision_config.cc)
target_include_directories(needlepick_vision PUBLIC ${CMAKE_SOURCE_DIR}/src)
# OpenCV headers are system headers so that their warnings do not fail our -Werror build.
target_include_directories(needlepick_vision SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(needlepick_vision PUBLIC needlepick_core needlepick_record ${OpenCV_LIBS})
needlepick_target(needlepick_vision)
