# The simulated dVRK, by part, each a library of its own with dependencies one way:
#   arm/      needlepick_sim_arm        the simulated PSM, cable error model, judge, arm config
#             needlepick_sim_arm_accuracy  `firmware_sim accuracy` (arm + world + calibration)
#   world/    needlepick_sim_world      scene, needle, workspace, assistant, grasp model/outcome
#             needlepick_sim_render     renderer, simulated camera, synthetic StereoSource (OpenCV)
#   backend/  needlepick_sim_backend    the `sim` RobotIo backend (SimRobotIo) registered in
#                                       robot_io's make_robot_io
#   streamer/ needlepick_sim_streamer   the sawSocketStreamer emulation, and the executable
# arm and world depend on core, kinematics and the RobotIo interface (the renderer on vision);
# nothing in src/ outside evaluation and app depends on them ...
add_subdirectory(arm)
add_subdirectory(world)
add_subdirectory(backend)
add_subdirectory(streamer)

# ... and nothing in those stages links them, checked at configure time.
include(${CMAKE_SOURCE_DIR}/cmake/sim_isolation.cmake)
