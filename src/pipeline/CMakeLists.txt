# pipeline library: the only module that owns threads — the real-time runner (capture,
# tracking, estimation, task and 1 kHz control threads) and the evaluation's parallel_for.
add_library(needlepick_pipeline
  mcap_recorder.cc
  realtime_runner.cc
  realtime_runner_task.cc
  rt_thread.cc)
find_package(Threads REQUIRED)
target_link_libraries(needlepick_pipeline PUBLIC needlepick_control needlepick_robot_io
  needlepick_vision needlepick_record Threads::Threads)
needlepick_target(needlepick_pipeline)
