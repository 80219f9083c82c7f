# The Orocos KDL rebuild of the PSM chain used by tests/perf/ik_bench must be the same chain as
# PsmModel; this test proves it (FK and Jacobian). Included from this directory's CMakeLists.txt.
set(NEEDLEPICK_KDL_HELPER_DIR ${CMAKE_CURRENT_LIST_DIR}/../../perf)
include(${NEEDLEPICK_KDL_HELPER_DIR}/orocos_kdl.cmake)

needlepick_add_test(NAME kinematics_kdl_test
  SOURCES ${CMAKE_CURRENT_LIST_DIR}/kdl_chain_test.cc ${NEEDLEPICK_KDL_HELPER_DIR}/kdl_psm_chain.cc
  LIBS needlepick_kinematics needlepick::orocos_kdl LABELS unit)
target_include_directories(kinematics_kdl_test PRIVATE ${NEEDLEPICK_KDL_HELPER_DIR})
