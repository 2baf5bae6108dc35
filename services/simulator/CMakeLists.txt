# simulator service: the pure library lives here; the renderer in render/, the gRPC adapter
# and main in grpc/.
add_subdirectory(render)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/grpc/CMakeLists.txt)
  add_subdirectory(grpc)
endif()
