# controller service: motion logic here; the Dynamixel bus backend in dynamixel/; the gRPC
# adapter and main in grpc/.
add_subdirectory(dynamixel)

# Pure controller library: Pix2Base, safety envelope, trajectories, motion plans, executor,
# the per-session arm registry.
clasp_library(clasp_controller_core
  SOURCES pix2base.cc scene_clearance.cc trajectory.cc safety_envelope.cc motion_plan.cc executor.cc motion_controller.cc
          arm_registry.cc controller_metrics.cc
  LIBS clasp_robot clasp_cell clasp_common clasp_metrics Eigen3::Eigen ${OpenCV_LIBS} absl::status absl::statusor
       absl::strings absl::time absl::synchronization)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/grpc/CMakeLists.txt)
  add_subdirectory(grpc)
endif()
