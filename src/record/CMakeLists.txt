# record library: MCAP files of what the pipeline publishes, written from the specification
# (https://mcap.dev/spec) since Debian 12 packages no C++ MCAP library. zlib provides CRC-32.
find_package(ZLIB REQUIRED)
add_library(needlepick_record mcap_writer.cc)
target_link_libraries(needlepick_record PUBLIC needlepick_core PRIVATE ZLIB::ZLIB)
needlepick_target(needlepick_record)
