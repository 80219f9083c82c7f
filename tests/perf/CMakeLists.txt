# Benchmarks report figures (JSON on stdout); they are built with the tests but are not CTest
# tests, so no timing ever fails a build.
include(kinematics.cmake)
include(sim.cmake)
include(render.cmake)
