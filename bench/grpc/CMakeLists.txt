# Stage RPCs against a bare echo of the same bytes, in one process and one run (issue 18).
if(NOT TARGET clasp_perception_grpc)
  return()
endif()
add_library(clasp_bench_echo_proto STATIC ${CMAKE_CURRENT_SOURCE_DIR}/echo.proto)
target_link_libraries(clasp_bench_echo_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
target_include_directories(clasp_bench_echo_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
get_target_property(CLASP_BENCH_GRPC_PLUGIN gRPC::grpc_cpp_plugin LOCATION)
protobuf_generate(TARGET clasp_bench_echo_proto LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET clasp_bench_echo_proto LANGUAGE grpc
  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=${CLASP_BENCH_GRPC_PLUGIN}"
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})

clasp_bench(grpc_bench
  SOURCES grpc_bench.cc
  LIBS clasp_bench_echo_proto clasp_simulator_grpc clasp_controller_grpc clasp_perception_grpc
       clasp_reasoner_grpc clasp_judger_grpc clasp_data_files absl::flags absl::flags_parse
       absl::flags_usage)
if(TARGET grpc_bench)
  target_compile_definitions(grpc_bench PRIVATE
    CLASP_PERCEPTION_MODEL_NAME="${CLASP_PERCEPTION_MODEL_NAME}")
endif()
