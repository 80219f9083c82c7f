include(arm_tests.cmake)
include(scene_tests.cmake)
include(renderer_tests.cmake)
include(backend_tests.cmake)

# No firmware_sim include in the controller's stages (src/core ... src/pipeline).
add_test(NAME firmware_sim_isolation_test
  COMMAND ${CMAKE_COMMAND} -DNEEDLEPICK_ROOT=${CMAKE_SOURCE_DIR}
    -P ${CMAKE_CURRENT_SOURCE_DIR}/sim_isolation_test.cmake)
set_tests_properties(firmware_sim_isolation_test PROPERTIES LABELS unit)
