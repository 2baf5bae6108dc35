clasp_test(judger_test SOURCES judger_test.cc ${PROJECT_SOURCE_DIR}/tests/reasoner/fake_openai_server.cc LIBS clasp_judger Threads::Threads TIMEOUT 60)
