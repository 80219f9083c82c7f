# tool marker observer tests (owner: tool-marker helper): the band found and triangulated in
# frames of the simulated endoscope, so they need the renderer.
needlepick_add_test(NAME tool_marker_test
  SOURCES tool_marker_observer_test.cc
  LIBS needlepick_vision needlepick_sim_render
  LABELS unit)
