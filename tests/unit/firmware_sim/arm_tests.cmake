# firmware_sim arm tests: simulated PSM dynamics and state machine, the judge, the arm config.
needlepick_add_test(NAME firmware_sim_arm_test
  SOURCES psm_arm_test.cc judge_test.cc arm_config_test.cc cable_error_model_test.cc
  LIBS needlepick_sim_arm LABELS unit)

# `firmware_sim accuracy`: the arm's tip error against the registration of its true tips.
needlepick_add_test(NAME firmware_sim_accuracy_test
  SOURCES arm_accuracy_test.cc
  LIBS needlepick_sim_arm_accuracy LABELS unit)
needlepick_add_test(NAME firmware_sim_accuracy_cli_test
  SOURCES accuracy_cli_test.cc
  LIBS needlepick_sim_arm LABELS unit)
add_dependencies(firmware_sim_accuracy_cli_test firmware_sim)
