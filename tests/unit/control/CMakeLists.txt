include(control.cmake)
