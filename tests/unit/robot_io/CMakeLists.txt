include(dvrk_tests.cmake)
