# vision library (stereo rig, sources, marker tracking, triangulation, needle pose)
