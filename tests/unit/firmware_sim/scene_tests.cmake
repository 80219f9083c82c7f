# firmware_sim scene tests: needle geometry, workspace, assistant motion, grasp model and
# outcome, scene config and the scene itself.
needlepick_add_test(NAME firmware_sim_scene_test
  SOURCES
    assistant_motion_test.cc
    grasp_contact_test.cc
    grasp_model_test.cc
    grasp_outcome_test.cc
    needle_test.cc
    scene_config_test.cc
    scene_test.cc
    workspace_test.cc
  LIBS needlepick_sim_world
  LABELS unit)
needlepick_add_test(NAME firmware_sim_grasp_alloc_test
  SOURCES grasp_alloc_test.cc
  LIBS needlepick_sim_world
  LABELS unit)
