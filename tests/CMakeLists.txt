# Catch2 v2 (Debian package) through CTest. One executable per module, mirroring src/.
add_library(needlepick_catch_main STATIC catch_main.cc)
target_compile_options(needlepick_catch_main PRIVATE ${NEEDLEPICK_TEST_SANITIZE_OPTIONS})

# Everything the TSan stage runs: the tests labelled "threaded".
add_custom_target(needlepick_threaded_tests)
target_link_libraries(needlepick_catch_main PUBLIC Catch2::Catch2)

# needlepick_add_test(NAME <name> SOURCES <files> LIBS <libs> [LABELS <label>] [SERIAL]) — one
# label: unit, integration or threaded (threaded tests also run under TSan). SERIAL: real-time
# tests that must not share the two cores with other tests.
function(needlepick_add_test)
  cmake_parse_arguments(T "SERIAL" "NAME" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${T_NAME} ${T_SOURCES})
  # needlepick_data_paths: support/shipped_config.h finds the configuration as the executables do.
  target_link_libraries(${T_NAME} PRIVATE needlepick_catch_main needlepick_data_paths ${T_LIBS})
  target_include_directories(${T_NAME} PRIVATE ${CMAKE_SOURCE_DIR}/tests)
  target_compile_definitions(${T_NAME} PRIVATE
    NEEDLEPICK_CONFIG_DIR="${NEEDLEPICK_CONFIG_DIR}"
    NEEDLEPICK_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}"
    NEEDLEPICK_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  needlepick_target(${T_NAME})
  target_compile_options(${T_NAME} PRIVATE ${NEEDLEPICK_TEST_SANITIZE_OPTIONS})
  set_target_properties(${T_NAME} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  # A test case that ran without checking anything fails (--warn NoAssertions), and so does a
  # spec that matches no test case (Catch2 v2 takes one --warn: that one through its message).
  if(T_SERIAL)
    catch_discover_tests(${T_NAME} EXTRA_ARGS --warn NoAssertions
      PROPERTIES LABELS "${T_LABELS}" RUN_SERIAL TRUE
      FAIL_REGULAR_EXPRESSION "No test cases matched")
  else()
    catch_discover_tests(${T_NAME} EXTRA_ARGS --warn NoAssertions
      PROPERTIES LABELS "${T_LABELS}" FAIL_REGULAR_EXPRESSION "No test cases matched")
  endif()
  if("threaded" IN_LIST T_LABELS)
    add_dependencies(needlepick_threaded_tests ${T_NAME})
  endif()
endfunction()

# CTest splits test names at ';', so a TEST_CASE named with one would be registered as a spec
# that matches nothing (and, before --warn NoTests, "pass" without running): refuse it here.
file(GLOB_RECURSE NEEDLEPICK_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
foreach(source ${NEEDLEPICK_TEST_SOURCES})
  file(STRINGS ${source} bad_names REGEX "TEST_CASE\\(\"[^\"]*;")
  if(bad_names)
    message(FATAL_ERROR "${source}: a TEST_CASE name contains ';' (CTest splits it): ${bad_names}")
  endif()
endforeach()

add_subdirectory(unit)
add_subdirectory(integration)
add_subdirectory(fuzz)

# The status page in Debian's chromium driven by npm playwright-core: opens the page
# of a real `needlepick run`, clicks Start grasp, waits for DONE, saves screenshots under
# build/artifacts/browser. Label "browser"; run alone (it is a real-time grasp).
find_program(NEEDLEPICK_NODE node REQUIRED)
add_test(NAME browser_status_page_test
  COMMAND ${NEEDLEPICK_NODE} ${CMAKE_SOURCE_DIR}/tests/browser/status_page_test.mjs
    --server-cmd "${CMAKE_RUNTIME_OUTPUT_DIRECTORY}/needlepick run --listen 127.0.0.1:0"
    --out ${CMAKE_BINARY_DIR}/artifacts/browser)
set_tests_properties(browser_status_page_test PROPERTIES LABELS browser RUN_SERIAL TRUE
  TIMEOUT 300)
if(NEEDLEPICK_BUILD_PERF)
  add_subdirectory(perf)
endif()
