# perception service: the pure library lives here; the gRPC adapter and main in grpc/.

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/grpc/CMakeLists.txt)
  add_subdirectory(grpc)
endif()
