# NEEDLEPICK_SANITIZE=address,undefined or thread instruments every target of the build.
if(NEEDLEPICK_SANITIZE)
  message(STATUS "needlepick: sanitizers ${NEEDLEPICK_SANITIZE}")
  add_compile_options(-fsanitize=${NEEDLEPICK_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${NEEDLEPICK_SANITIZE})
endif()
