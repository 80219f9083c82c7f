# Orocos KDL for the KDL comparison (tests/perf/ik_bench and tests/unit/kinematics/kdl.cmake).
# Debian's liborocos-kdl-dev 1.5.1 ships a config file that defines only variables
# (orocos_kdl_LIBRARIES is the bare name "orocos-kdl", orocos_kdl_INCLUDE_DIRS holds Eigen), no
# imported target, so wrap them in one; its include directory is SYSTEM so that KDL's own
# warnings never fail a -Werror build. GLOBAL so the unit and perf directories share it.
if(NOT TARGET needlepick::orocos_kdl)
  find_package(orocos_kdl REQUIRED)
  find_path(NEEDLEPICK_KDL_INCLUDE_DIR kdl/chain.hpp HINTS ${orocos_kdl_INCLUDE_DIRS} REQUIRED)
  find_library(NEEDLEPICK_KDL_LIBRARY NAMES ${orocos_kdl_LIBRARIES} orocos-kdl REQUIRED)
  add_library(needlepick::orocos_kdl INTERFACE IMPORTED GLOBAL)
  target_include_directories(needlepick::orocos_kdl SYSTEM INTERFACE ${NEEDLEPICK_KDL_INCLUDE_DIR})
  target_link_libraries(needlepick::orocos_kdl INTERFACE ${NEEDLEPICK_KDL_LIBRARY} Eigen3::Eigen)
endif()
