# Warnings for every needlepick target; NEEDLEPICK_WERROR (on in CI) makes them errors.
add_library(needlepick_warnings INTERFACE)
target_compile_options(needlepick_warnings INTERFACE
  -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion -Wnon-virtual-dtor
  -Wold-style-cast -Wcast-align -Woverloaded-virtual -Wdouble-promotion
  -Wimplicit-fallthrough)
# -Wnull-dereference is left out: at -O2 GCC 12 reports it inside inlined Boost.Asio and Eigen
# code (a middle-end warning that system-header rules cannot silence).
if(NEEDLEPICK_WERROR)
  target_compile_options(needlepick_warnings INTERFACE -Werror)
endif()

# Third-party headers (Eigen, OpenCV, Boost) are included as system headers so that their own
# warnings do not fail our build.
function(needlepick_target target)
  target_link_libraries(${target} PRIVATE needlepick_warnings)
endfunction()
