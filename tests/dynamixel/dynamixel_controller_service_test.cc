// Issue 15 through the controller's gRPC API: clasp.v1.ControllerService over the real driver
// (DynamixelArm on a pty against the servo emulator). A hardware error mid-motion ends the
// call with a clear status naming the servo and the arm holding; GetArmFaults names it;
// RebootServo + ReconnectArm bring the arm back without restarting the process.

#include <memory>
#include <string>

#include "clasp/v1/controller.grpc.pb.h"
#include "gmock/gmock.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "services/controller/dynamixel/dxl_emulator.h"
#include "services/controller/dynamixel/dynamixel_arm.h"
#include "services/controller/grpc/controller_service.h"
#include "services/controller/grpc/serialized_arm.h"
#include "tests/status_matchers.h"

namespace clasp::controller {
namespace {

using ::clasp::testing::IsOk;
using ::testing::HasSubstr;
namespace dxl = ::clasp::dynamixel;

struct Stack {
  std::unique_ptr<dxl::EmulatorServer> emulator;
  std::unique_ptr<ControllerServiceImpl> service;
  std::unique_ptr<grpc::Server> server;
  std::unique_ptr<v1::ControllerService::Stub> stub;
};

Stack MakeStack(dxl::EmulatorOptions emulator_options) {
  Stack st;
  emulator_options.time_constant = absl::Milliseconds(20);
  auto emulator = dxl::EmulatorServer::CreatePty(emulator_options);
  EXPECT_THAT(emulator, IsOk());
  st.emulator = std::move(*emulator);
  st.emulator->Start();
  DynamixelArmOptions arm_options;
  arm_options.device = st.emulator->device_path();
  arm_options.bus.timeout_margin = absl::Milliseconds(50);
  arm_options.bus.max_attempts = 5;
  auto opened = DynamixelArm::Open(arm_options);
  EXPECT_THAT(opened, IsOk());
  auto arm =
      std::make_shared<std::unique_ptr<Arm>>(std::make_unique<SerializedArm>(std::move(*opened)));
  EXPECT_THAT((*arm)->Connect(), IsOk());
  ControllerServiceOptions options;
  options.planner.control_period = arm_options.control_period;
  options.executor.pacing = ExecutorOptions::Pacing::kRealTime;
  options.ignore_session_ids = true;  // as clasp-controller --arm=dynamixel
  st.service = std::make_unique<ControllerServiceImpl>(
      ArmFactory([arm](const std::string&) -> absl::StatusOr<std::unique_ptr<Arm>> {
        if (*arm == nullptr) return absl::FailedPreconditionError("the real arm is already in use");
        return std::move(*arm);
      }),
      options);
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(st.service.get());
  st.server = builder.BuildAndStart();
  EXPECT_GT(port, 0);
  st.stub = v1::ControllerService::NewStub(
      grpc::CreateChannel("127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials()));
  return st;
}

grpc::Status MoveJoints(Stack& st, std::initializer_list<double> q, v1::MoveToResponse* response) {
  v1::MoveToRequest request;
  for (double v : q) request.mutable_joints()->add_position_rad(v);
  request.set_speed_scale(1.0);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
  return st.stub->MoveTo(&context, request, response);
}

TEST(DynamixelControllerService, FaultMidMotionThenRebootAndReconnectOverGrpc) {
  dxl::EmulatorOptions faults;
  faults.hardware_error_id = 4;                            // the elbow overloads...
  faults.hardware_error_after = absl::Milliseconds(1500);  // ...while the arm moves
  Stack st = MakeStack(faults);

  {
    v1::GetArmFaultsResponse response;
    grpc::ClientContext context;
    ASSERT_TRUE(st.stub->GetArmFaults(&context, {}, &response).ok());
    EXPECT_TRUE(response.connected());
    EXPECT_EQ(response.faults_size(), 0);
  }

  // Back and forth between home and a raised pose until the fault ends a motion.
  grpc::Status failed;
  for (int i = 0; i < 20 && failed.ok(); ++i) {
    v1::MoveToResponse response;
    failed = i % 2 == 0 ? MoveJoints(st, {0, 0, 0, 0, 0, 0}, &response)
                        : MoveJoints(st, {0.3, -0.5, 0.5, 0, 0.5, 0}, &response);
  }
  EXPECT_EQ(failed.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << failed.error_message();
  EXPECT_THAT(failed.error_message(), HasSubstr("servo 4 (elbow)"));
  // The healthy servos hold still (goal = present); only the faulted one lost torque.
  absl::SleepFor(absl::Milliseconds(200));
  st.emulator->WithEmulator([](const dxl::Wx250sBusEmulator& e) {
    for (uint8_t id : {1, 2, 6, 7, 8}) {
      const auto goal = static_cast<int32_t>(e.ReadField(id, dxl::ct::kGoalPosition, 4));
      const auto present = static_cast<int32_t>(e.ReadField(id, dxl::ct::kPresentPosition, 4));
      EXPECT_NEAR(goal, present, 30) << "servo " << int(id);
      EXPECT_EQ(e.ReadField(id, dxl::ct::kTorqueEnable, 1), 1u) << "servo " << int(id);
    }
    EXPECT_EQ(e.ReadField(4, dxl::ct::kTorqueEnable, 1), 0u);
  });

  {
    v1::GetArmFaultsResponse response;
    grpc::ClientContext context;
    ASSERT_TRUE(st.stub->GetArmFaults(&context, {}, &response).ok());
    EXPECT_FALSE(response.connected());
    ASSERT_EQ(response.faults_size(), 1);
    EXPECT_EQ(response.faults(0).servo_id(), 4);
    EXPECT_EQ(response.faults(0).servo(), "elbow");
    EXPECT_EQ(response.faults(0).hardware_error_status(), dxl::kHwErrorOverload);
    EXPECT_EQ(response.faults(0).description(), "overload");
    EXPECT_THAT(response.last_error(), HasSubstr("servo 4 (elbow)"));
  }
  {
    v1::RebootServoRequest request;
    request.set_servo_id(-1);
    v1::RebootServoResponse response;
    grpc::ClientContext context;
    const grpc::Status s = st.stub->RebootServo(&context, request, &response);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), HasSubstr("servo_id"));
  }
  {
    v1::RebootServoResponse response;
    grpc::ClientContext context;
    ASSERT_TRUE(st.stub->RebootServo(&context, {}, &response).ok());  // 0: every faulted one
    ASSERT_EQ(response.rebooted_servo_ids_size(), 2);
    EXPECT_EQ(response.rebooted_servo_ids(0), 4);
    EXPECT_EQ(response.rebooted_servo_ids(1), 5);
    EXPECT_EQ(response.faults_size(), 0);
  }
  {
    v1::ReconnectArmResponse response;
    grpc::ClientContext context;
    const grpc::Status s = st.stub->ReconnectArm(&context, {}, &response);
    ASSERT_TRUE(s.ok()) << s.error_message();
    EXPECT_TRUE(response.joint_state().torque_enabled());
  }
  // Same process, same arm: it moves again.
  v1::MoveToResponse response;
  const grpc::Status moved = MoveJoints(st, {0, 0, 0, 0, 0, 0}, &response);
  EXPECT_TRUE(moved.ok()) << moved.error_message();
  for (double q : response.joint_state().position_rad()) EXPECT_NEAR(q, 0.0, 0.03);
  st.server->Shutdown();
}

}  // namespace
}  // namespace clasp::controller
