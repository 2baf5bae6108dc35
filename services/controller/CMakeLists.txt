# controller service: motion logic here; the Dynamixel bus backend in dynamixel/; the gRPC
# adapter and main in grpc/.
add_subdirectory(dynamixel)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/grpc/CMakeLists.txt)
  add_subdirectory(grpc)
endif()
