# The robot cell model: one description of arm, gripper, table, zones, camera mount and
# contacts that every service derives its limits from. No gRPC here.
clasp_library(clasp_cell
  SOURCES cell.cc
  LIBS clasp_common clasp_robot Eigen3::Eigen absl::status absl::strings)
