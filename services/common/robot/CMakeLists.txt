# Robot model library: the WidowX 250S description as data, forward and inverse kinematics.
clasp_library(clasp_robot
  SOURCES wx250s.cc kinematics.cc
  LIBS clasp_common Eigen3::Eigen absl::status absl::statusor absl::strings)
