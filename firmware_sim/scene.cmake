# Scene model sources of needlepick_firmware_sim: workspace boards, needle and markers, the
# assistant's grasper and its motion, the grasp/contact model and the grasp outcome.
target_sources(needlepick_firmware_sim PRIVATE
  assistant_motion.cc
  grasp_model.cc
  grasp_outcome.cc
  needle.cc
  scene.cc
  scene_config.cc
  workspace.cc)
