# NEEDLEPICK_SANITIZE=address,undefined or thread instruments every target of the build.
if(NEEDLEPICK_SANITIZE)
  message(STATUS "needlepick: sanitizers ${NEEDLEPICK_SANITIZE}")
  add_compile_options(-fsanitize=${NEEDLEPICK_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${NEEDLEPICK_SANITIZE})
endif()
if(NEEDLEPICK_SANITIZE MATCHES "thread")
  # GCC warns that TSan does not model std::atomic_thread_fence, which Boost.Asio uses inside its
  # executors; our own hand-offs use acquire/release operations only, which TSan does model.
  add_compile_options(-Wno-tsan)
endif()
