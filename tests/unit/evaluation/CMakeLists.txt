include(report.cmake)
