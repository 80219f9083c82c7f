# renderer tests: the stereo endoscope renderer (markers at their ground-truth pixels, occlusion,
# lighting and sensor options, calibration boards) and the synthetic StereoSource with its
# fault injection.
needlepick_add_test(NAME firmware_sim_renderer_test
  SOURCES
    stereo_renderer_test.cc
    camera_effects_test.cc
    synthetic_stereo_source_test.cc
    sim_camera_test.cc
  LIBS needlepick_sim_render
  LABELS unit)
