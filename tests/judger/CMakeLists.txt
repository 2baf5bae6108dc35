clasp_test(judger_test SOURCES judger_test.cc ${PROJECT_SOURCE_DIR}/tests/reasoner/fake_openai_server.cc LIBS clasp_judger Threads::Threads TIMEOUT 60)
# 300 perturbed simulated pick-and-place attempts (the README's judger figure).
clasp_test(judger_sim_judge_test SOURCES sim_judge_test.cc
  LIBS clasp_sim_trial clasp_judger clasp_reasoner Threads::Threads LABELS eval TIMEOUT 300)
# Issue 11: the execution outcome over the wire, GrpcJudger -> JudgerService (in-process).
clasp_test(judger_outcome_wire_test SOURCES judger_outcome_wire_test.cc
  LIBS clasp_judger_grpc clasp_coordinator_grpc TIMEOUT 60)
