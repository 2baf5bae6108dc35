# Deployment files (deploy/k8s/, deploy/docker-compose.yml) checked against the installed
# binaries' flags (their --helpfull): fast, unit.
clasp_test(deploy_manifest_test SOURCES manifest_test.cc yaml_subset.cc
  LIBS absl::status absl::statusor absl::strings TIMEOUT 60)
string(REPLACE ";" "," installed_list "${CLASP_INSTALLED_BINARIES}")
target_compile_definitions(deploy_manifest_test PRIVATE
  CLASP_INSTALLED_BINARIES="${installed_list}"
  CLASP_SOURCE_DIR_DEFAULT="${PROJECT_SOURCE_DIR}" CLASP_BIN_DIR_DEFAULT="${PROJECT_BINARY_DIR}/bin")
# The binaries' --helpfull is read at run time: build them with the test.
foreach(binary ${CLASP_INSTALLED_BINARIES})
  if(TARGET ${binary})
    add_dependencies(deploy_manifest_test ${binary})
  endif()
endforeach()
