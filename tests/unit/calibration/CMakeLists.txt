needlepick_add_test(NAME calibration_test
  SOURCES absolute_orientation_test.cc stereo_calibration_test.cc transform_file_test.cc
    workspace_calibration_test.cc
  LIBS needlepick_calibration LABELS unit)
