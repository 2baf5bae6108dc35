# Test support: the gmock StatusIs matcher and helpers shared by all tests.
add_library(clasp_test_support INTERFACE)
target_include_directories(clasp_test_support INTERFACE ${PROJECT_SOURCE_DIR})
target_link_libraries(clasp_test_support INTERFACE GTest::gmock absl::status absl::statusor)

# One folder per service, mirroring services/.
foreach(dir common camera robot render simulator dynamixel controller perception reasoner judger coordinator integration
    evaluation
    deploy data)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
