# Pick-and-place with ground-truth grasps through ControllerService on simulated arms (the
# trials of tests/controller/sim_pick_place_trial).
add_executable(sim_pick_place_eval sim_pick_place_eval.cc)
target_link_libraries(sim_pick_place_eval PRIVATE clasp_controller_sim_pick_place)
set_target_properties(sim_pick_place_eval PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
clasp_warnings(sim_pick_place_eval)

# Issue 11: which motion phase moves which object the arm is not carrying (ground truth per
# phase on the in-process stack's sort and clutter tasks).
clasp_bench(controller_disturbance_diag
  SOURCES disturbance_diag.cc
  LIBS clasp_sort_evaluation)
if(TARGET controller_disturbance_diag)
  target_compile_definitions(controller_disturbance_diag PRIVATE
    CLASP_PERCEPTION_MODEL_NAME="${CLASP_PERCEPTION_MODEL_NAME}")
endif()
