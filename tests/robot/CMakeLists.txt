clasp_test(robot_kinematics_test SOURCES kinematics_test.cc LIBS clasp_robot TIMEOUT 60)
