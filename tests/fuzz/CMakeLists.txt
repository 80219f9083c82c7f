# Fuzz targets for the parsers fed from the network and from files (docs/fuzzing.md): one
# <name>_fuzzer.cc each, seed corpus in corpus/<name>/, dictionary in dict/<name>.dict.
#
# NEEDLEPICK_FUZZ=ON (clang; scripts/fuzz): libFuzzer executables bin/fuzz_<name>. Only the
# parsers' own sources and the core library are compiled, instrumented, rather than the module
# libraries: those pull in OpenCV stages, KDL, the simulator and Beast, minutes of compiling
# that no target exercises.
# Otherwise: each target is linked with corpus_runner.cc into a test that replays its corpus
# (the seeds and the regression inputs of past findings) in every build, with g++ and under
# ASan+UBSan.
set(NEEDLEPICK_FUZZ_TARGETS rpc_request foxglove_message crtk_datagram config mcap_reader)

if(NEEDLEPICK_FUZZ)
  find_package(OpenCV 4.6 REQUIRED COMPONENTS core video)
  set(src ${CMAKE_SOURCE_DIR}/src)
  add_library(needlepick_fuzz_parsers STATIC
    ${src}/server/rpc.cc
    ${src}/server/foxglove_protocol.cc
    ${src}/robot_io/robot_io.cc
    ${src}/robot_io/crtk_json.cc
    ${src}/robot_io/robot_io_config.cc
    ${src}/control/task_config.cc
    ${src}/vision/needle_model.cc
    ${src}/vision/vision_config.cc
    ${src}/app/system_config.cc
    ${src}/record/mcap_reader.cc
    ${src}/record/mcap_reader_messages.cc
    ${src}/record/mcap_records.cc)
  find_package(ZLIB REQUIRED)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(NEEDLEPICK_ZSTD REQUIRED IMPORTED_TARGET libzstd)
  pkg_check_modules(NEEDLEPICK_LZ4 REQUIRED IMPORTED_TARGET liblz4)
  target_link_libraries(needlepick_fuzz_parsers PUBLIC needlepick_core ${OpenCV_LIBS}
    ZLIB::ZLIB PkgConfig::NEEDLEPICK_ZSTD PkgConfig::NEEDLEPICK_LZ4)
  # OpenCV headers are system headers so that their warnings do not fail our -Werror build.
  target_include_directories(needlepick_fuzz_parsers SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
  needlepick_target(needlepick_fuzz_parsers)
  set(libs_rpc_request needlepick_fuzz_parsers)
  set(libs_foxglove_message needlepick_fuzz_parsers)
  set(libs_crtk_datagram needlepick_fuzz_parsers)
  set(libs_config needlepick_fuzz_parsers)
  set(libs_mcap_reader needlepick_fuzz_parsers)
else()
  set(libs_rpc_request needlepick_server)
  set(libs_foxglove_message needlepick_server)
  set(libs_crtk_datagram needlepick_robot_io_api)
  set(libs_config needlepick_app_lib needlepick_control needlepick_vision)
  set(libs_mcap_reader needlepick_record)
endif()

foreach(name IN LISTS NEEDLEPICK_FUZZ_TARGETS)
  if(NEEDLEPICK_FUZZ)
    set(exe fuzz_${name})
    add_executable(${exe} ${name}_fuzzer.cc)
    target_compile_options(${exe} PRIVATE -fsanitize=fuzzer)
    target_link_options(${exe} PRIVATE -fsanitize=fuzzer)
  else()
    set(exe fuzz_${name}_corpus)
    add_executable(${exe} ${name}_fuzzer.cc corpus_runner.cc)
    set_target_properties(${exe} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
    add_test(NAME fuzz_corpus_${name}
      COMMAND ${exe} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
    set_tests_properties(fuzz_corpus_${name} PROPERTIES LABELS unit)
  endif()
  target_link_libraries(${exe} PRIVATE ${libs_${name}})
  target_include_directories(${exe} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(${exe} PRIVATE NEEDLEPICK_CONFIG_DIR="${NEEDLEPICK_CONFIG_DIR}")
  needlepick_target(${exe})
endforeach()
