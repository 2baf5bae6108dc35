# Camera sources and calibration files (services/camera/), clasp-calibrate's board fits.
clasp_test(camera_source_test SOURCES camera_source_test.cc LIBS clasp_camera_source TIMEOUT 60)
if(TARGET clasp_board_calibration)
  clasp_test(camera_calibration_test SOURCES calibration_test.cc
    LIBS clasp_board_calibration clasp_camera_source TIMEOUT 120)
endif()
if(TARGET clasp-calibrate)
  # Runs the clasp-calibrate binary on rendered PNG files.
  clasp_test(camera_calibrate_cli_test SOURCES calibrate_cli_test.cc
    LIBS clasp_board_calibration clasp_camera_source LABELS e2e TIMEOUT 120)
  add_dependencies(camera_calibrate_cli_test clasp-calibrate)
endif()
