# Controller unit tests: the pure library against synthetic cameras and the FakeArm.
clasp_library(clasp_controller_fake_arm
  SOURCES fake_arm.cc
  LIBS clasp_robot absl::status absl::statusor absl::synchronization absl::time absl::strings)

clasp_test(clasp_controller_pix2base_test SOURCES pix2base_test.cc
  LIBS clasp_controller_core TIMEOUT 60)
clasp_test(clasp_controller_trajectory_test SOURCES trajectory_test.cc
  LIBS clasp_controller_core TIMEOUT 60)
clasp_test(clasp_controller_motion_plan_test SOURCES motion_plan_test.cc
  LIBS clasp_controller_core TIMEOUT 60)
clasp_test(clasp_controller_executor_test SOURCES executor_test.cc
  LIBS clasp_controller_core clasp_controller_fake_arm TIMEOUT 60)
# Issue 11: named execution outcomes (slip, blocked release, ...) on scripted arm signals.
clasp_test(clasp_controller_executor_outcome_test SOURCES executor_outcome_test.cc
  LIBS clasp_controller_core clasp_controller_fake_arm TIMEOUT 60)
clasp_test(clasp_controller_arm_registry_test SOURCES arm_registry_test.cc
  LIBS clasp_controller_core clasp_controller_fake_arm TIMEOUT 60)

# Simulated arm end to end: ground-truth grasps through ControllerService over SimArm on an
# in-process simulator (shared with bench/controller/sim_pick_place_eval).
clasp_library(clasp_controller_sim_pick_place
  SOURCES sim_pick_place_trial.cc
  LIBS clasp_controller_grpc clasp_simulator_grpc clasp_perception)
clasp_test(clasp_controller_sim_pick_place_test SOURCES sim_pick_place_test.cc
  LIBS clasp_controller_sim_pick_place LABELS eval TIMEOUT 180)

# Issue 19: idle arms are released; many short sessions leave the thread count flat (eval:
# 500 simulator sessions, ~8 s).
clasp_test(clasp_controller_session_lifetime_test SOURCES session_lifetime_test.cc
  LIBS clasp_controller_grpc clasp_simulator_grpc LABELS eval TIMEOUT 180)
# Issue 11: slips on the simulated arm, named from the finger gap and checked by ground truth.
clasp_test(clasp_controller_executor_slip_sim_test SOURCES executor_slip_sim_test.cc
  LIBS clasp_controller_sim_pick_place clasp_coordinator_grpc clasp_judger_grpc LABELS eval
  TIMEOUT 120)
# Issue 11: the scene height map from depth and the planner's clearance of it.
clasp_test(clasp_controller_scene_clearance_test SOURCES scene_clearance_test.cc
  LIBS clasp_controller_core TIMEOUT 60)
# Issue 11: by ground truth, sorts and tight clutter leave the objects the arm does not carry
# where they were (eval, ~20 s).
clasp_test(clasp_controller_scene_clearance_eval_test SOURCES scene_clearance_eval_test.cc
  LIBS clasp_sort_evaluation LABELS eval TIMEOUT 180)
