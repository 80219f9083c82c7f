# ik_bench: closed-form, DLS and combined IK against Orocos KDL's LMA and NR_JL solvers on the
# same chain and the same poses (docs/kinematics.md). Built into build/bin; not a CTest test.
include(${CMAKE_CURRENT_LIST_DIR}/orocos_kdl.cmake)

add_executable(ik_bench ik_bench.cc kdl_psm_chain.cc)
target_link_libraries(ik_bench PRIVATE needlepick_kinematics needlepick::orocos_kdl)
# support/shipped_config.h: the shipped configuration, found as the executables find theirs.
target_link_libraries(ik_bench PRIVATE needlepick_data_paths)
target_include_directories(ik_bench PRIVATE ${CMAKE_SOURCE_DIR}/tests)
needlepick_target(ik_bench)
