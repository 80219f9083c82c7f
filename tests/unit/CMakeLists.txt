add_subdirectory(core)
add_subdirectory(kinematics)
add_subdirectory(app)
