# NEEDLEPICK_SANITIZE=address,undefined or thread instruments every target of the build.
if(NEEDLEPICK_SANITIZE)
  message(STATUS "needlepick: sanitizers ${NEEDLEPICK_SANITIZE}")
  add_compile_options(-fsanitize=${NEEDLEPICK_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${NEEDLEPICK_SANITIZE})
endif()
# The tests' own sources (the drivers, not the code under test) leave out UBSan's null and
# alignment checks: they instrument every pointer and reference use, which in the drivers' Catch2,
# Eigen and OpenCV template code doubles the instrumented compile (measured: 84 s -> 43 s for one
# batch of the vision library). The code under test keeps them, and ASan still reports a null or
# misaligned access that faults. See tests/CMakeLists.txt.
if(NEEDLEPICK_SANITIZE MATCHES "undefined")
  set(NEEDLEPICK_TEST_SANITIZE_OPTIONS -fno-sanitize=null,alignment)
else()
  set(NEEDLEPICK_TEST_SANITIZE_OPTIONS "")
endif()
if(NEEDLEPICK_SANITIZE MATCHES "thread")
  # GCC warns that TSan does not model std::atomic_thread_fence, which Boost.Asio uses inside its
  # executors; our own hand-offs use acquire/release operations only, which TSan does model.
  add_compile_options(-Wno-tsan)
endif()
