clasp_test(reasoner_decision_json_test SOURCES decision_json_test.cc LIBS clasp_reasoner TIMEOUT 60)
clasp_test(reasoner_analytic_test SOURCES analytic_planner_test.cc LIBS clasp_reasoner TIMEOUT 120)
clasp_test(reasoner_vlm_backend_test SOURCES vlm_backend_test.cc fake_openai_server.cc
  LIBS clasp_reasoner Threads::Threads TIMEOUT 120)
clasp_test(reasoner_facade_test SOURCES reasoner_test.cc LIBS clasp_reasoner clasp_judger TIMEOUT 60)
