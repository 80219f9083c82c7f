include(sim_tests.cmake)
include(dvrk_tests.cmake)
