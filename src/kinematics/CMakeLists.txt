add_library(needlepick_kinematics
  psm_kinematics_config.cc
  psm_model.cc)
target_link_libraries(needlepick_kinematics PUBLIC needlepick_core)
target_compile_definitions(needlepick_kinematics PRIVATE
  NEEDLEPICK_CONFIG_DIR="${NEEDLEPICK_CONFIG_DIR}")
needlepick_target(needlepick_kinematics)
