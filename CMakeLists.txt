cmake_minimum_required(VERSION 3.25)
project(clasp VERSION 0.1.0 LANGUAGES C CXX)

# The C++ standard is set once, here.
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# Default: Release, optimised without debug info. Release is -O2 here, not CMake's -O3: the
# same code as RelWithDebInfo (what the measured figures were taken with; -g does not change
# code generation, nor the -Werror warnings) in ~25 % less compile time, where -O3 adds ~10 %.
# -DCMAKE_BUILD_TYPE=RelWithDebInfo (or Debug) when debug info is wanted.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
foreach(lang C CXX)
  if(CMAKE_${lang}_FLAGS_RELEASE STREQUAL "-O3 -DNDEBUG")
    set(CMAKE_${lang}_FLAGS_RELEASE "-O2 -DNDEBUG" CACHE STRING
        "Flags used by the ${lang} compiler during Release builds." FORCE)
  endif()
endforeach()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
  set(CMAKE_C_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

# Fuzzing (scripts/fuzz): clang, all code instrumented for libFuzzer with ASan and UBSan;
# only the fuzz/ targets are meant to be built in such a tree.
option(CLASP_FUZZ "Build the libFuzzer targets of fuzz/ (clang)" OFF)
if(CLASP_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined
                      -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(ClaspHelpers)

# Dependencies: all from Debian 12 packages (scripts/install-deps.sh).
find_package(Threads REQUIRED)
# protobuf 3.21 on Debian ships no CMake config: CMake's FindProtobuf module.
find_package(Protobuf REQUIRED)
# find_package(gRPC CONFIG) needs /usr/bin/grpc_cpp_plugin (protobuf-compiler-grpc).
find_package(gRPC CONFIG REQUIRED)
find_package(absl CONFIG REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
# OpenCV core, imgproc, imgcodecs, ml only, found without OpenCVConfig.cmake (Debian ships
# it only in libopencv-dev, which pulls in every module): cmake/FindClaspOpenCV.cmake. It
# defines the opencv_* targets and OpenCV_LIBS / OpenCV_INCLUDE_DIRS as the config would.
find_package(ClaspOpenCV REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CURL REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(GTest REQUIRED)
find_package(benchmark QUIET)
find_package(PkgConfig REQUIRED)
# ODE has only pkg-config (ode.pc, double precision).
pkg_check_modules(ODE REQUIRED IMPORTED_TARGET ode)

enable_testing()

# Run-time data (services/common/data_files.h): PREFIX/share/clasp after `cmake --install`,
# and the same layout staged in the build tree so that BUILD/bin/* find it the same way.
# Paths inside the data directory:
set(CLASP_PERCEPTION_MODEL_NAME perception/classifier.yml.gz)
set(CLASP_DATA_BUILD_DIR ${PROJECT_BINARY_DIR}/share/clasp)
configure_file(services/perception/model/classifier.yml.gz
  ${CLASP_DATA_BUILD_DIR}/${CLASP_PERCEPTION_MODEL_NAME} COPYONLY)
# What `cmake --install` puts in PREFIX/bin (the rules are at the end of this file); the
# deployment files may run only these (tests/deploy/manifest_test.cc).
set(CLASP_INSTALLED_BINARIES clasp-simulator clasp-controller clasp-perception clasp-reasoner
    clasp-judger clasp-coordinator clasp-stack clasp clasp-health-probe clasp-dxl-emulator
    clasp-train-perception clasp-calibrate clasp-eval clasp-data)

add_subdirectory(proto)
add_subdirectory(services/common)
add_subdirectory(services/camera)
add_subdirectory(services/simulator)
add_subdirectory(services/controller)
add_subdirectory(services/perception)
add_subdirectory(services/reasoner)
add_subdirectory(services/judger)
add_subdirectory(services/coordinator)
add_subdirectory(tools)
add_subdirectory(tests)
if(benchmark_FOUND)
  add_subdirectory(bench)
endif()
if(CLASP_FUZZ)
  add_subdirectory(fuzz)
endif()

# `cmake --install BUILD --prefix P`: P/bin/ (the services, clasp-stack, the clasp CLI, the
# health probe, the servo emulator, the classifier trainer) and P/share/clasp/ (data). The
# binaries find the data relative to themselves, so P can be moved or copied (docs/DEPLOY.md).
include(GNUInstallDirs)
# `cmake --build BUILD --target clasp_installed_binaries` builds exactly what is installed.
add_custom_target(clasp_installed_binaries)
foreach(binary ${CLASP_INSTALLED_BINARIES})
  if(TARGET ${binary})  # absent only with CLASP_SKIP_INCOMPLETE_TARGETS
    install(TARGETS ${binary} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
    add_dependencies(clasp_installed_binaries ${binary})
  endif()
endforeach()
get_filename_component(model_subdir ${CLASP_PERCEPTION_MODEL_NAME} DIRECTORY)
install(FILES ${CLASP_DATA_BUILD_DIR}/${CLASP_PERCEPTION_MODEL_NAME}
  DESTINATION ${CMAKE_INSTALL_DATADIR}/clasp/${model_subdir})
