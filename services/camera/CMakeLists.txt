# Camera sources for real robots (a V4L2/USB camera, a video file, a folder of images) and the
# calibration file clasp-calibrate writes. A library only: the coordinator's robot stage owns
# the camera (README.md says why). videoio and calib3d are optional (FindClaspOpenCV.cmake):
# without them only folders of images are read and distortion must be zero.
set(_clasp_camera_cv ${OpenCV_LIBS})
set(_clasp_camera_defs "")
foreach(_m videoio calib3d)
  if(TARGET opencv_${_m})
    list(APPEND _clasp_camera_cv opencv_${_m})
    string(TOUPPER ${_m} _M)
    list(APPEND _clasp_camera_defs CLASP_HAVE_OPENCV_${_M}=1)
  endif()
endforeach()
clasp_library(clasp_camera_source SOURCES camera_source.cc calibration_file.cc
  LIBS clasp_common absl::status absl::statusor absl::strings nlohmann_json::nlohmann_json
       ${_clasp_camera_cv})
if(TARGET clasp_camera_source)
  target_compile_definitions(clasp_camera_source PUBLIC ${_clasp_camera_defs})
endif()
