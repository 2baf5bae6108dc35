# Finds the four OpenCV modules CLASP uses (core, imgproc, imgcodecs, ml) without
# OpenCVConfig.cmake. On Debian 12 that config file ships only in libopencv-dev, which
# depends on every module (viz/VTK, highgui/Qt, ...); scripts/install-deps.sh installs
# just libopencv-{core,imgproc,imgcodecs,ml}-dev, which have the headers and libraries
# but no config.
#
# Defines what OpenCVConfig.cmake would for these modules, so CMake files keep using
# ${OpenCV_LIBS}:
#   imported targets opencv_core opencv_imgproc opencv_imgcodecs opencv_ml
#   OpenCV_FOUND, OpenCV_VERSION, OpenCV_INCLUDE_DIRS, OpenCV_LIBS (the four targets)
# Hints: OpenCV_ROOT or CMAKE_PREFIX_PATH for a non-system install.

set(_clasp_opencv_modules core imgproc imgcodecs ml)

find_path(OpenCV_INCLUDE_DIR opencv2/core.hpp
  HINTS ${OpenCV_ROOT} ENV OpenCV_ROOT
  PATH_SUFFIXES include/opencv4 opencv4)

if(OpenCV_INCLUDE_DIR AND EXISTS "${OpenCV_INCLUDE_DIR}/opencv2/core/version.hpp")
  file(STRINGS "${OpenCV_INCLUDE_DIR}/opencv2/core/version.hpp" _clasp_opencv_version_lines
       REGEX "^#define CV_VERSION_(MAJOR|MINOR|REVISION)[ \t]+[0-9]+")
  foreach(_part MAJOR MINOR REVISION)
    string(REGEX REPLACE ".*#define CV_VERSION_${_part}[ \t]+([0-9]+).*" "\\1"
           _clasp_opencv_${_part} "${_clasp_opencv_version_lines}")
  endforeach()
  set(OpenCV_VERSION
      "${_clasp_opencv_MAJOR}.${_clasp_opencv_MINOR}.${_clasp_opencv_REVISION}")
endif()

set(_clasp_opencv_required OpenCV_INCLUDE_DIR)
foreach(_m ${_clasp_opencv_modules})
  find_library(OpenCV_${_m}_LIBRARY opencv_${_m} HINTS ${OpenCV_ROOT} ENV OpenCV_ROOT
               PATH_SUFFIXES lib lib64)
  list(APPEND _clasp_opencv_required OpenCV_${_m}_LIBRARY)
endforeach()

include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(ClaspOpenCV
  REQUIRED_VARS ${_clasp_opencv_required}
  VERSION_VAR OpenCV_VERSION)

if(ClaspOpenCV_FOUND)
  set(OpenCV_FOUND TRUE)
  set(OpenCV_INCLUDE_DIRS "${OpenCV_INCLUDE_DIR}")
  set(OpenCV_LIBS "")
  foreach(_m ${_clasp_opencv_modules})
    if(NOT TARGET opencv_${_m})
      add_library(opencv_${_m} SHARED IMPORTED)
      set_target_properties(opencv_${_m} PROPERTIES
        IMPORTED_LOCATION "${OpenCV_${_m}_LIBRARY}"
        INTERFACE_INCLUDE_DIRECTORIES "${OpenCV_INCLUDE_DIR}")
      # The modules' own dependencies, as OpenCVConfig.cmake links them.
      if(NOT _m STREQUAL "core")
        set_property(TARGET opencv_${_m} PROPERTY INTERFACE_LINK_LIBRARIES opencv_core)
      endif()
    endif()
    list(APPEND OpenCV_LIBS opencv_${_m})
  endforeach()
endif()

# Optional modules for the real robot (docs/REAL_ROBOT.md): videoio (V4L2 cameras and video
# files) and calib3d (clasp-calibrate, undistortion). Not in OpenCV_LIBS: the code that needs
# one links opencv_<module> when `TARGET opencv_<module>` exists and builds without it
# otherwise. Their Debian -dev packages cost, on top of the four above: videoio 59 packages,
# 28 MB download, 98 MB installed; calib3d (which pulls videoio and highgui/Qt5 through
# features2d-dev) 109 packages, 51 MB download, 186 MB installed.
foreach(_m videoio calib3d)
  if(ClaspOpenCV_FOUND AND EXISTS "${OpenCV_INCLUDE_DIR}/opencv2/${_m}.hpp")
    find_library(OpenCV_${_m}_LIBRARY opencv_${_m} HINTS ${OpenCV_ROOT} ENV OpenCV_ROOT
                 PATH_SUFFIXES lib lib64)
    if(OpenCV_${_m}_LIBRARY AND NOT TARGET opencv_${_m})
      add_library(opencv_${_m} SHARED IMPORTED)
      set_target_properties(opencv_${_m} PROPERTIES
        IMPORTED_LOCATION "${OpenCV_${_m}_LIBRARY}"
        INTERFACE_INCLUDE_DIRECTORIES "${OpenCV_INCLUDE_DIR}"
        INTERFACE_LINK_LIBRARIES "opencv_imgproc;opencv_core")
    endif()
    mark_as_advanced(OpenCV_${_m}_LIBRARY)
  endif()
endforeach()

mark_as_advanced(OpenCV_INCLUDE_DIR OpenCV_core_LIBRARY OpenCV_imgproc_LIBRARY
                 OpenCV_imgcodecs_LIBRARY OpenCV_ml_LIBRARY)
unset(_clasp_opencv_modules)
unset(_clasp_opencv_required)
unset(_clasp_opencv_version_lines)
