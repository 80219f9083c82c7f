needlepick_add_test(NAME kinematics_test
  SOURCES psm_model_test.cc psm_kinematics_config_test.cc
  LIBS needlepick_kinematics LABELS unit)
include(kdl.cmake)
