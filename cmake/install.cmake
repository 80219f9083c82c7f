# `cmake --install build --prefix P` lays out a relocatable installation:
#   P/bin/needlepick, P/bin/firmware_sim
#   P/share/needlepick/config   the shipped configuration, schemas and calibration files
#   P/share/needlepick/web      the status page and the vendored files it loads
# The executables find share/needlepick from their own location (../share/needlepick, see
# src/app/data_paths.h), so P may be copied or moved anywhere. Both directories are fixed here
# (not GNUInstallDirs' configurable ones) because that relative location is what the binaries
# look for; $NEEDLEPICK_DATA_DIR points them elsewhere.
set(NEEDLEPICK_INSTALL_DATA_DIR share/needlepick)

install(TARGETS needlepick firmware_sim RUNTIME DESTINATION bin)
install(DIRECTORY ${CMAKE_SOURCE_DIR}/config/ DESTINATION ${NEEDLEPICK_INSTALL_DATA_DIR}/config)

# What the server serves (src/server/server.cc): the page's own files, and under /vendor/ the
# files of web/node_modules the page loads (index.html's import map and script tags, app.js's
# imports), with their licences. Not package.json or the test tools among the npm packages.
set(needlepick_web ${CMAKE_SOURCE_DIR}/web)
set(needlepick_web_npm ${CMAKE_SOURCE_DIR}/web/node_modules)
set(needlepick_web_dest ${NEEDLEPICK_INSTALL_DATA_DIR}/web)
install(FILES ${needlepick_web}/index.html ${needlepick_web}/app.js ${needlepick_web}/style.css
  ${needlepick_web}/foxglove_layout.json
  DESTINATION ${needlepick_web_dest})
foreach(package three uplot)
  install(FILES ${needlepick_web_npm}/${package}/LICENSE
    DESTINATION ${needlepick_web_dest}/node_modules/${package})
endforeach()
install(FILES ${needlepick_web_npm}/three/build/three.module.js
  ${needlepick_web_npm}/three/build/three.core.js
  DESTINATION ${needlepick_web_dest}/node_modules/three/build)
install(FILES ${needlepick_web_npm}/three/examples/jsm/controls/OrbitControls.js
  DESTINATION ${needlepick_web_dest}/node_modules/three/examples/jsm/controls)
install(FILES ${needlepick_web_npm}/uplot/dist/uPlot.iife.min.js
  ${needlepick_web_npm}/uplot/dist/uPlot.min.css
  DESTINATION ${needlepick_web_dest}/node_modules/uplot/dist)
