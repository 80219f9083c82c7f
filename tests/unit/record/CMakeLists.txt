# The test parses the files back byte by byte with its own reader (hence zlib, for the CRCs) and
# has them read by an independent one: npm @mcap/core, through
# tests/integration/mcap_reader_check.mjs.
find_package(ZLIB REQUIRED)
needlepick_add_test(NAME record_mcap_writer_test
  SOURCES mcap_writer_test.cc
  LIBS needlepick_record ZLIB::ZLIB LABELS unit)
target_compile_definitions(record_mcap_writer_test PRIVATE
  NEEDLEPICK_MCAP_CHECK="${CMAKE_SOURCE_DIR}/tests/integration/mcap_reader_check.mjs")

# The reader: round trips with the writer, files laid out by hand as other writers do (zstd and
# lz4 chunks compressed here with the libraries), damaged files.
find_package(PkgConfig REQUIRED)
pkg_check_modules(NEEDLEPICK_TEST_ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(NEEDLEPICK_TEST_LZ4 REQUIRED IMPORTED_TARGET liblz4)
needlepick_add_test(NAME record_mcap_reader_test
  SOURCES mcap_reader_test.cc
  LIBS needlepick_record ZLIB::ZLIB PkgConfig::NEEDLEPICK_TEST_ZSTD PkgConfig::NEEDLEPICK_TEST_LZ4
  LABELS unit)
