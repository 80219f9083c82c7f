include(arm_tests.cmake)
include(scene_tests.cmake)
include(renderer_tests.cmake)
