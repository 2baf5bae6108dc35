clasp_test(judger_test SOURCES judger_test.cc LIBS clasp_judger TIMEOUT 60)
