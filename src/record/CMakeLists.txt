# record library: MCAP files of what the pipeline publishes, written and read from the
# specification (https://mcap.dev/spec) since Debian 12 packages no C++ MCAP library. zlib
# provides CRC-32; libzstd and liblz4 decompress the chunks of files other writers compressed.
find_package(ZLIB REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(NEEDLEPICK_ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(NEEDLEPICK_LZ4 REQUIRED IMPORTED_TARGET liblz4)
add_library(needlepick_record mcap_reader.cc mcap_reader_messages.cc mcap_records.cc
  mcap_writer.cc)
target_link_libraries(needlepick_record PUBLIC needlepick_core
  PRIVATE ZLIB::ZLIB PkgConfig::NEEDLEPICK_ZSTD PkgConfig::NEEDLEPICK_LZ4)
needlepick_target(needlepick_record)
