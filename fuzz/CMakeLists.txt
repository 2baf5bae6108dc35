# libFuzzer targets (configure with -DCLASP_FUZZ=ON and clang; scripts/fuzz does both). Each
# reads one input and must never crash, leak, hang or trip ASan/UBSan; a parser may reject
# the input with any status.
function(clasp_fuzzer name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
endfunction()

clasp_fuzzer(fuzz_dxl_packet SOURCES fuzz_dxl_packet.cc LIBS clasp_dynamixel)
clasp_fuzzer(fuzz_decision_json SOURCES fuzz_decision_json.cc LIBS clasp_reasoner)
clasp_fuzzer(fuzz_instruction SOURCES fuzz_instruction.cc LIBS clasp_language)
clasp_fuzzer(fuzz_proto_conversions SOURCES fuzz_proto_conversions.cc LIBS clasp_grpc_common)
