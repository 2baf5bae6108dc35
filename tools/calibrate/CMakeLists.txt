# clasp-calibrate (docs/REAL_ROBOT.md): built only when OpenCV calib3d was found
# (cmake/FindClaspOpenCV.cmake; scripts/install-deps.sh installs libopencv-calib3d-dev).
if(TARGET opencv_calib3d)
  clasp_library(clasp_board_calibration SOURCES board_calibration.cc
    LIBS clasp_camera_source clasp_common opencv_calib3d absl::status absl::statusor absl::strings)
  clasp_binary(clasp-calibrate SOURCES main.cc
    LIBS clasp_board_calibration clasp_camera_source absl::flags absl::flags_parse absl::flags_usage
         absl::strings)
else()
  message(STATUS "OpenCV calib3d not found: clasp-calibrate is not built")
endif()
