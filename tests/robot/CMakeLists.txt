clasp_test(robot_kinematics_test SOURCES kinematics_test.cc LIBS clasp_robot TIMEOUT 60)
clasp_test(cell_test SOURCES cell_test.cc
  LIBS clasp_cell clasp_grpc_common clasp_controller_grpc clasp_reasoner clasp_judger
       clasp_simulator_core
  TIMEOUT 60)
