# Every folder plugins/<kind>s/<name>/ with a CMakeLists.txt is a plugin:
# adding one needs no change here or in the host.
foreach(kind envs encoders agents)
  file(GLOB children LIST_DIRECTORIES true "${CMAKE_CURRENT_SOURCE_DIR}/${kind}/*")
  list(SORT children)
  foreach(child ${children})
    if(EXISTS "${child}/CMakeLists.txt")
      add_subdirectory(${child})
    endif()
  endforeach()
endforeach()
