# Integration tests: dvrk backend against the standalone firmware_sim over loopback UDP.
needlepick_add_test(NAME dvrk_firmware_sim_test
  SOURCES dvrk_firmware_sim_test.cc
  LIBS needlepick_robot_io Boost::headers
  LABELS integration)
# The UDP test peer is shared with the unit tests of the dvrk backend.
target_include_directories(dvrk_firmware_sim_test PRIVATE ${CMAKE_SOURCE_DIR}/tests/unit/robot_io)
add_dependencies(dvrk_firmware_sim_test firmware_sim)

needlepick_add_test(NAME run_backends_test
  SOURCES run_backends_test.cc
  LIBS Boost::headers nlohmann_json::nlohmann_json
  LABELS integration)
target_include_directories(run_backends_test PRIVATE ${CMAKE_SOURCE_DIR}/tests/unit/robot_io)
add_dependencies(run_backends_test firmware_sim needlepick)

# Closed-loop lock-step trials of the pick-up task (issue 6).
needlepick_add_test(NAME closed_loop_task_test
  SOURCES closed_loop_task_test.cc
  LIBS needlepick_evaluation
  LABELS integration)
add_dependencies(closed_loop_task_test needlepick)

# The network API against a real `needlepick run` (issue 7): codes, token, Origin/Host, hostile
# input, subscriptions, a stalled client, a grasp with 40 clients, Foxglove. Python with Debian's
# python3-websockets; real time, so alone.
add_test(NAME api_protocol_test
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/api_protocol_test.py
    --binary $<TARGET_FILE:needlepick>)
set_tests_properties(api_protocol_test PROPERTIES TIMEOUT 300 LABELS integration RUN_SERIAL TRUE)
