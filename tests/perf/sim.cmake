# Lock-step simulation benchmark: 60 s of simulated time of the sim backend at 1 kHz; prints one
# JSON object (wall time, speed-up factor, servo tracking error). Lands in build/bin.
add_executable(lockstep_bench lockstep_bench.cc)
target_link_libraries(lockstep_bench PRIVATE needlepick_sim_backend)
# support/shipped_config.h: the shipped configuration, found as the executables find theirs.
target_link_libraries(lockstep_bench PRIVATE needlepick_data_paths)
target_include_directories(lockstep_bench PRIVATE ${CMAKE_SOURCE_DIR}/tests)
needlepick_target(lockstep_bench)
