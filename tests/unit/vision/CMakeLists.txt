needlepick_add_test(NAME vision_test
  SOURCES
    synthetic_scene.cc
    stereo_rig_test.cc
    triangulator_test.cc
    marker_detector_test.cc
    perception_test.cc
    needle_estimator_test.cc
    stereo_source_test.cc
    mcap_stereo_source_test.cc
    vision_config_test.cc
    frame_check_test.cc
    image_pose_fit_test.cc
    marker_track_test.cc
    stereo_matcher_test.cc
    marker_identifier_test.cc
    reacquisition_test.cc
    marker_tracker_test.cc
  LIBS needlepick_vision LABELS unit)
include(tool_marker.cmake)
