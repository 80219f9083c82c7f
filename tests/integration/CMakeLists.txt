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

# Closed-loop lock-step trials of the pick-up task.
needlepick_add_test(NAME closed_loop_task_test
  SOURCES closed_loop_task_test.cc
  LIBS needlepick_evaluation
  LABELS integration)
add_dependencies(closed_loop_task_test needlepick)

# The network API against a real `needlepick run`: codes, token, Origin/Host, hostile
# input, subscriptions, a stalled client, a grasp with 40 clients, Foxglove. Python with Debian's
# python3-websockets; real time, so alone.
add_test(NAME api_protocol_test
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/api_protocol_test.py
    --binary $<TARGET_FILE:needlepick>)
set_tests_properties(api_protocol_test PROPERTIES TIMEOUT 300 LABELS integration RUN_SERIAL TRUE)

# The Foxglove channels read by Foxglove's own client library (npm @foxglove/ws-protocol over
# npm ws, installed by scripts/setup) during a grasp: stamps, pairing of images and
# annotations, calibrations, validity. Real time, so alone.
find_program(NEEDLEPICK_NODE node REQUIRED)
add_test(NAME foxglove_client_test
  COMMAND ${NEEDLEPICK_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/foxglove_client_test.mjs
    --server-cmd "$<TARGET_FILE:needlepick> run --listen 127.0.0.1:0")
set_tests_properties(foxglove_client_test PROPERTIES TIMEOUT 300 LABELS integration
  RUN_SERIAL TRUE)

# `run --record` during a grasp stopped by SIGTERM, read back by npm @mcap/core
# (mcap_reader_check.mjs); an unwritable path ends the run. Real time, so alone.
add_test(NAME mcap_record_test
  COMMAND ${NEEDLEPICK_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/mcap_record_test.mjs
    --binary $<TARGET_FILE:needlepick> --out ${CMAKE_BINARY_DIR}/artifacts/mcap_record)
set_tests_properties(mcap_record_test PROPERTIES TIMEOUT 300 LABELS integration RUN_SERIAL TRUE)

# `evaluate --record DIR`: one MCAP file per trial, read back by npm @mcap/core and validated
# against @foxglove/schemas; recording changes no trial; an unwritable folder ends the command.
# Lock-step (simulated time), so it runs beside other tests.
add_test(NAME evaluate_record_test
  COMMAND ${NEEDLEPICK_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/evaluate_record_test.mjs
    --binary $<TARGET_FILE:needlepick> --out ${CMAKE_BINARY_DIR}/artifacts/evaluate_record)
set_tests_properties(evaluate_record_test PROPERTIES TIMEOUT 300 LABELS integration)

# Robot-link and process faults: the dvrk backend against the standalone firmware_sim
# with 20 % loss, duplication and reordering in both directions and a link outage (grasps
# succeed or hold), and `needlepick` SIGKILLed mid-grasp (the arm holds still; a restarted
# controller stays IDLE and does not move it). Real time, so alone.
add_test(NAME robot_link_faults_test
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/robot_link_faults_test.py
    --binary $<TARGET_FILE:needlepick> --firmware-sim $<TARGET_FILE:firmware_sim>
    --config-dir ${NEEDLEPICK_CONFIG_DIR})
set_tests_properties(robot_link_faults_test PROPERTIES TIMEOUT 600 LABELS integration
  RUN_SERIAL TRUE)

# Start-up refuses corrupt, missing or mismatched configuration and calibration files, naming
# the file and the field: every file `run` loads, through `run --check` and `run`.
add_test(NAME run_config_test
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/run_config_test.py
    --binary $<TARGET_FILE:needlepick> --config-dir ${NEEDLEPICK_CONFIG_DIR})
set_tests_properties(run_config_test PROPERTIES TIMEOUT 300 LABELS integration)

# `needlepick track` on images the test draws itself.
needlepick_add_test(NAME track_command_test
  SOURCES track_command_test.cc
  LIBS needlepick_vision nlohmann_json::nlohmann_json
  LABELS integration)
add_dependencies(track_command_test needlepick)

# `needlepick run` with a video from `needlepick render --still` as its camera: /api/status
# reports the needle pose of the files' ground truth (through the shipped calibration), and
# start_grasp is refused in front of the sim robot unless camera.with_sim_robot. Real time, so
# alone.
add_test(NAME video_run_test
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/video_run_test.py
    --binary $<TARGET_FILE:needlepick> --config-dir ${NEEDLEPICK_CONFIG_DIR})
set_tests_properties(video_run_test PROPERTIES TIMEOUT 300 LABELS integration RUN_SERIAL TRUE)

# Our MCAP reader on files of Foxglove's writer (npm @mcap/core): chunked, zstd and lz4 chunks
# (compressed by the zstd and lz4 tools), unchunked, without summary, cut short, damaged — read
# back exactly through the mcap_read_dump driver.
add_executable(mcap_read_dump mcap_read_dump.cc)
target_link_libraries(mcap_read_dump PRIVATE needlepick_record nlohmann_json::nlohmann_json)
set_target_properties(mcap_read_dump PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
needlepick_target(mcap_read_dump)
add_test(NAME mcap_interop_test
  COMMAND ${NEEDLEPICK_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/mcap_interop_test.mjs
    --reader $<TARGET_FILE:mcap_read_dump> --out ${CMAKE_BINARY_DIR}/artifacts/mcap_interop)
set_tests_properties(mcap_interop_test PROPERTIES TIMEOUT 120 LABELS integration)

# A recorded run replayed through perception: `run --record`, then `track --mcap` (the needle
# tracked on most frames) and `run` with camera.source "mcap" at recorded and full speed
# (/api/status: the needle tracked, every pair delivered). Real time, so alone.
add_test(NAME mcap_replay_test
  COMMAND ${NEEDLEPICK_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/mcap_replay_test.mjs
    --binary $<TARGET_FILE:needlepick> --config-dir ${NEEDLEPICK_CONFIG_DIR}
    --out ${CMAKE_BINARY_DIR}/artifacts/mcap_replay)
set_tests_properties(mcap_replay_test PROPERTIES TIMEOUT 300 LABELS integration RUN_SERIAL TRUE)

# A relocatable installation: `cmake --install` into a temporary prefix, moved elsewhere, its
# `needlepick run --check`, `run` (the page, every file it loads, /api/status, SIGTERM) and
# firmware_sim run from there with the source tree hidden (a mount namespace, where allowed);
# no build-machine path in the binaries; a binary without its share/ refuses naming where it
# looked; NEEDLEPICK_DATA_DIR. Real time (`run`), so alone.
# A sanitizer build (tests only, never installed) keeps source paths in its instrumentation.
set(NEEDLEPICK_INSTALL_TEST_SANITIZED "")
if(NEEDLEPICK_SANITIZE)
  set(NEEDLEPICK_INSTALL_TEST_SANITIZED --sanitized)
endif()
add_test(NAME install_test
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/install_test.py
    --cmake ${CMAKE_COMMAND} --build-dir ${CMAKE_BINARY_DIR} --source-dir ${CMAKE_SOURCE_DIR}
    ${NEEDLEPICK_INSTALL_TEST_SANITIZED})
set_tests_properties(install_test PROPERTIES TIMEOUT 300 LABELS integration RUN_SERIAL TRUE)
