cmake_minimum_required(VERSION 3.25)
project(needlepick VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

# Executables land in build/bin.
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

option(NEEDLEPICK_WERROR "Treat warnings as errors" OFF)
set(NEEDLEPICK_SANITIZE "" CACHE STRING "Sanitizers: '', 'address,undefined' or 'thread'")
option(NEEDLEPICK_BUILD_TESTS "Build the tests" ON)
option(NEEDLEPICK_BUILD_PERF "Build the benchmarks in tests/perf" ON)
option(NEEDLEPICK_FUZZ "Build only the libFuzzer targets of tests/fuzz (clang; scripts/fuzz)" OFF)
# A unity build compiles each target's sources in batches of 8 as one translation unit, so that
# the templates of Eigen, OpenCV, Beast and Catch2 are instantiated and optimised once per batch
# rather than once per file: 22 % less compiler time for the whole tree (measured, cold, g++ 12
# -O2 -g: 1672 s -> 1311 s). Off for quick one-file rebuilds while editing.
option(NEEDLEPICK_UNITY_BUILD "Compile each target's sources in batches (CMake unity build)" ON)
set(CMAKE_UNITY_BUILD ${NEEDLEPICK_UNITY_BUILD})
# mold links 4-5 times faster than GNU ld (needlepick with debug information: 5.3 s -> 1.0 s);
# scripts/setup installs it; without it the compiler's default linker is used.
option(NEEDLEPICK_MOLD "Link with mold when it is installed" ON)
if(NEEDLEPICK_MOLD)
  find_program(NEEDLEPICK_MOLD_PROGRAM mold)
  if(NEEDLEPICK_MOLD_PROGRAM)
    add_link_options(-fuse-ld=mold)
  endif()
endif()

include(cmake/warnings.cmake)
include(cmake/sanitizers.cmake)

# The binaries name no path of the build machine (an installation is relocatable and the build
# reproducible): __FILE__ in assertion messages (OpenCV's CV_Assert) and the debug information
# name the sources relative to the checkout, src/vision/triangulator.cc (the build tree as
# build/...). A debugger finds them when started in the checkout (gdb: `directory CHECKOUT`).
# ccache still shares its cache between checkouts (measured with ccache 4.7: a second checkout
# at another path hits).
add_compile_options(-ffile-prefix-map=${CMAKE_SOURCE_DIR}/=)
cmake_path(IS_PREFIX CMAKE_SOURCE_DIR "${CMAKE_BINARY_DIR}" NORMALIZE NEEDLEPICK_BINARY_IN_SOURCE)
if(NOT NEEDLEPICK_BINARY_IN_SOURCE)
  add_compile_options(-ffile-prefix-map=${CMAKE_BINARY_DIR}/=)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.11 REQUIRED)
find_package(Threads REQUIRED)
# Boost.Asio/Beast are header-only; GLOBAL so every directory sees Boost::headers.
find_package(Boost 1.81 REQUIRED GLOBAL)

# The checkout's configuration, read by the tests as test data. The executables compile in no
# path: they find config/ and web/ at run time in ../share/needlepick beside themselves, or in
# $NEEDLEPICK_DATA_DIR (src/app/data_paths.h). The build tree has that layout too:
# build/share/needlepick/{config,web} link to the checkout's, so build/bin/needlepick (and the
# tests in build/tests) read the checkout's files, edits included.
set(NEEDLEPICK_CONFIG_DIR "${CMAKE_SOURCE_DIR}/config")
file(MAKE_DIRECTORY ${CMAKE_BINARY_DIR}/share/needlepick)
foreach(part config web)
  file(CREATE_LINK ${CMAKE_SOURCE_DIR}/${part} ${CMAKE_BINARY_DIR}/share/needlepick/${part}
    SYMBOLIC)
endforeach()

if(NEEDLEPICK_FUZZ)
  # The libFuzzer build (docs/fuzzing.md): the core library and the parsers under test,
  # instrumented for coverage, ASan and UBSan; nothing else of the project.
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "NEEDLEPICK_FUZZ needs clang and libFuzzer: -DCMAKE_CXX_COMPILER=clang++-14")
  endif()
  if(NEEDLEPICK_SANITIZE)
    message(FATAL_ERROR "NEEDLEPICK_FUZZ brings its own sanitizers: leave NEEDLEPICK_SANITIZE empty")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all
    -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
  add_subdirectory(src/core)
  add_subdirectory(tests/fuzz)
  return()
endif()

add_subdirectory(src/core)
add_subdirectory(src/record)
add_subdirectory(src/kinematics)
add_subdirectory(src/vision)
add_subdirectory(src/calibration)
add_subdirectory(src/robot_io)
add_subdirectory(firmware_sim)
add_subdirectory(src/control)
add_subdirectory(src/evaluation)
add_subdirectory(src/bench)
add_subdirectory(src/pipeline)
add_subdirectory(src/server)
add_subdirectory(src/app)
include(cmake/install.cmake)

if(NEEDLEPICK_BUILD_TESTS)
  # `scripts/run` installs only what builds the executables (scripts/setup --build-only); the
  # tests come with the full set-up that scripts/test runs (CTest's --no-tests=error there fails
  # a run that built none).
  find_package(Catch2 2.13 QUIET)
  if(Catch2_FOUND)
    enable_testing()
    include(Catch)
    add_subdirectory(tests)
  else()
    message(WARNING "Catch2 2.13 not found: the tests are not built (scripts/setup installs it)")
  endif()
endif()

# `cmake --build build --target format-check` fails on any file clang-format would change;
# `--target format` rewrites them.
file(GLOB_RECURSE NEEDLEPICK_FORMAT_SOURCES CONFIGURE_DEPENDS
  ${CMAKE_SOURCE_DIR}/src/*.h ${CMAKE_SOURCE_DIR}/src/*.cc
  ${CMAKE_SOURCE_DIR}/firmware_sim/*.h ${CMAKE_SOURCE_DIR}/firmware_sim/*.cc
  ${CMAKE_SOURCE_DIR}/tests/*.h ${CMAKE_SOURCE_DIR}/tests/*.cc)
find_program(CLANG_FORMAT NAMES clang-format clang-format-14)
if(CLANG_FORMAT)
  add_custom_target(format-check
    COMMAND ${CLANG_FORMAT} --dry-run --Werror ${NEEDLEPICK_FORMAT_SOURCES}
    WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} COMMENT "clang-format check" VERBATIM)
  add_custom_target(format
    COMMAND ${CLANG_FORMAT} -i ${NEEDLEPICK_FORMAT_SOURCES}
    WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} COMMENT "clang-format" VERBATIM)
endif()
