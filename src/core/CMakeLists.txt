add_library(needlepick_core
  config.cc
  frames.cc
  status.cc)
target_include_directories(needlepick_core PUBLIC ${CMAKE_SOURCE_DIR}/src)
target_link_libraries(needlepick_core
  PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json Threads::Threads)
needlepick_target(needlepick_core)
