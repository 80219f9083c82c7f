# Stereo endoscope renderer (library needlepick_firmware_renderer) and the synthetic StereoSource.
# A library of its own so that the arm, the scene and the UDP streamer never pull in OpenCV.
find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgproc imgcodecs calib3d)

add_library(needlepick_firmware_renderer
  render_config.cc
  render_raycast.cc
  render_sensor.cc
  render_solids.cc
  sim_camera.cc
  stereo_renderer.cc
  synthetic_stereo_source.cc)
target_include_directories(needlepick_firmware_renderer PUBLIC ${CMAKE_SOURCE_DIR})
# OpenCV headers are system headers so that their warnings do not fail our -Werror build.
target_include_directories(needlepick_firmware_renderer SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(needlepick_firmware_renderer
  PUBLIC needlepick_firmware_sim needlepick_vision ${OpenCV_LIBS})
needlepick_target(needlepick_firmware_renderer)
# The per-pixel sensor loops (blur aside, the bulk of a frame's time) only vectorise with
# GCC's -O3 cost model; the rest of the renderer does not need it.
set_source_files_properties(render_sensor.cc PROPERTIES COMPILE_OPTIONS "-O3")
