# The simulated world. needlepick_sim_world: workspace boards, needle and markers, the
# assistant's grasper and its motion, the grasp/contact model and the grasp outcome, the scene
# and its config; depends on core and kinematics only.
add_library(needlepick_sim_world
  assistant_motion.cc
  grasp_contact.cc
  grasp_model.cc
  grasp_outcome.cc
  needle.cc
  scene.cc
  scene_config.cc
  workspace.cc)
target_include_directories(needlepick_sim_world PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(needlepick_sim_world PUBLIC needlepick_kinematics)
needlepick_target(needlepick_sim_world)

# needlepick_sim_render: the stereo endoscope renderer, the synthetic StereoSource and the
# simulated camera (registered as make_stereo_source's "sim" kind). A library of its own so
# that the arm, the scene, the sim backend and the UDP streamer never pull in OpenCV.
find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
add_library(needlepick_sim_render
  render_config.cc
  render_raycast.cc
  render_scene.cc
  render_sensor.cc
  render_solids.cc
  sim_camera.cc
  stereo_renderer.cc
  synthetic_stereo_source.cc)
target_include_directories(needlepick_sim_render PUBLIC ${CMAKE_SOURCE_DIR})
# OpenCV headers are system headers so that their warnings do not fail our -Werror build.
target_include_directories(needlepick_sim_render SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(needlepick_sim_render
  PUBLIC needlepick_sim_world needlepick_vision ${OpenCV_LIBS})
needlepick_target(needlepick_sim_render)
# The per-pixel sensor loops (blur aside, the bulk of a frame's time) only vectorise with
# GCC's -O3 cost model; the rest of the renderer does not need it.
set_source_files_properties(render_sensor.cc PROPERTIES COMPILE_OPTIONS "-O3")
