add_library(needlepick_kinematics
  psm_kinematics_config.cc
  psm_model.cc)
target_link_libraries(needlepick_kinematics PUBLIC needlepick_core)
needlepick_target(needlepick_kinematics)
