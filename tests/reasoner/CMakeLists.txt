clasp_test(reasoner_decision_json_test SOURCES decision_json_test.cc LIBS clasp_reasoner TIMEOUT 60)
clasp_test(reasoner_analytic_test SOURCES analytic_planner_test.cc LIBS clasp_reasoner TIMEOUT 120)
clasp_test(reasoner_vlm_backend_test SOURCES vlm_backend_test.cc fake_openai_server.cc
  LIBS clasp_reasoner Threads::Threads TIMEOUT 120)
clasp_test(reasoner_facade_test SOURCES reasoner_test.cc LIBS clasp_reasoner clasp_judger TIMEOUT 60)

# Grasp trials in the simulator (in-process simulator + ControllerService over SimArm), shared
# by the reasoner's and the judger's simulator measurements.
clasp_library(clasp_sim_trial
  SOURCES sim_trial.cc
  LIBS clasp_controller_grpc clasp_simulator_grpc clasp_perception clasp_common)
clasp_test(reasoner_sim_grasp_test SOURCES sim_grasp_test.cc
  LIBS clasp_sim_trial clasp_reasoner Threads::Threads LABELS eval TIMEOUT 120)
# Issue 11: the execution outcome in the feedback memory and the heuristic's reaction to it.
clasp_test(reasoner_feedback_memory_outcome_test SOURCES feedback_memory_outcome_test.cc
  LIBS clasp_reasoner TIMEOUT 60)
