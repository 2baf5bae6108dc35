# Benchmarks: programs that print what they measured. One folder per service.
foreach(dir render simulator dynamixel controller perception reasoner judger coordinator grpc data)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
