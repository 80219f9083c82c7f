# Renderer benchmark: stereo pairs/s of the simulated endoscope at 640x480 and 1920x1080 on one
# core; prints one JSON object. Lands in build/bin.
add_executable(render_bench render_bench.cc)
target_link_libraries(render_bench PRIVATE needlepick_sim_render)
# support/shipped_config.h: the shipped configuration, found as the executables find theirs.
target_link_libraries(render_bench PRIVATE needlepick_data_paths)
target_include_directories(render_bench PRIVATE ${CMAKE_SOURCE_DIR}/tests)
needlepick_target(render_bench)
