# Project-wide helpers. Warnings are errors for project code only (not generated code).

# Developer convenience while several people edit one tree: with this ON, a target whose
# sources do not exist yet is skipped with a warning instead of failing the configure.
# Off by default, and CI never sets it.
option(CLASP_SKIP_INCOMPLETE_TARGETS "Skip targets with missing source files" OFF)

# Sets ${out} to TRUE when the target should be skipped (see above).
function(clasp_incomplete name out)
  set(${out} FALSE PARENT_SCOPE)
  if(NOT CLASP_SKIP_INCOMPLETE_TARGETS)
    return()
  endif()
  foreach(src ${ARGN})
    if(NOT IS_ABSOLUTE ${src})
      set(src ${CMAKE_CURRENT_SOURCE_DIR}/${src})
    endif()
    if(NOT EXISTS ${src})
      message(WARNING "skipping ${name}: ${src} does not exist yet")
      set(${out} TRUE PARENT_SCOPE)
      return()
    endif()
  endforeach()
endfunction()
function(clasp_warnings target)
  if(CLASP_FUZZ)
    # clang's warnings differ from g++'s; the g++ build is the one that keeps them at zero.
    target_compile_options(${target} PRIVATE -Wall -Wextra)
  else()
    target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Werror)
  endif()
endfunction()

# clasp_library(NAME SOURCES ... [LIBS ...]): one static library per component.
function(clasp_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  clasp_incomplete(${name} skip ${ARG_SOURCES})
  if(skip)
    return()
  endif()
  add_library(${name} STATIC ${ARG_SOURCES})
  target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(${name} PUBLIC ${ARG_LIBS})
  clasp_warnings(${name})
endfunction()

# clasp_binary(NAME SOURCES ... [LIBS ...]): an executable placed in build/bin.
function(clasp_binary name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  clasp_incomplete(${name} skip ${ARG_SOURCES})
  if(skip)
    return()
  endif()
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS})
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
  clasp_warnings(${name})
endfunction()

# clasp_test(NAME SOURCES ... [LIBS ...] [LABELS ...] [TIMEOUT s]): a GoogleTest binary run by ctest.
# LABELS (default `unit`): `unit` runs in seconds and links libraries only; `eval` runs many
# simulated scenes and guards a published figure; `e2e` starts processes or a multi-service
# stack. `ctest -L unit` is the fast set.
function(clasp_test name)
  cmake_parse_arguments(ARG "" "TIMEOUT" "SOURCES;LIBS;LABELS" ${ARGN})
  clasp_incomplete(${name} skip ${ARG_SOURCES})
  if(skip)
    return()
  endif()
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} clasp_test_support GTest::gtest GTest::gmock GTest::gtest_main)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
  clasp_warnings(${name})
  add_test(NAME ${name} COMMAND ${name})
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 300)
  endif()
  set_tests_properties(${name} PROPERTIES TIMEOUT ${ARG_TIMEOUT}
    ENVIRONMENT "CLASP_BIN_DIR=${PROJECT_BINARY_DIR}/bin;CLASP_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
  if(NOT ARG_LABELS)
    set(ARG_LABELS unit)
  endif()
  set_tests_properties(${name} PROPERTIES LABELS "${ARG_LABELS}")
endfunction()

# clasp_bench(NAME SOURCES ... [LIBS ...]): a Google Benchmark program in build/bench.
function(clasp_bench name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  clasp_incomplete(${name} skip ${ARG_SOURCES})
  if(skip)
    return()
  endif()
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} benchmark::benchmark)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
  clasp_warnings(${name})
endfunction()
