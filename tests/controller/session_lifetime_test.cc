// Issue 19: a controller serving many short simulator sessions keeps its resources bounded.
// Each session's arm holds a step stream (a thread on each side); arms idle past
// ControllerServiceOptions::arm_idle_timeout are released, so 500 sessions created, driven
// and closed leave the process's thread count where it started.
#include <dirent.h>

#include <cstdio>
#include <memory>
#include <string>

#include "absl/time/clock.h"
#include "gtest/gtest.h"
#include "services/common/grpc/server.h"
#include "services/common/status_macros.h"
#include "services/controller/grpc/controller_service.h"
#include "services/controller/grpc/sim_arm.h"
#include "services/simulator/grpc/simulator_service.h"
#include "tests/test_server_options.h"

namespace clasp::controller {
namespace {

int ThreadCount() {
  int n = 0;
  if (DIR* d = opendir("/proc/self/task")) {
    while (dirent* e = readdir(d)) n += e->d_name[0] != '.';
    closedir(d);
  }
  return n;
}

// gRPC's pools grow with concurrent calls and shrink a moment later; on a loaded machine the
// count after a burst of calls settles within a few seconds. The count once it has held
// still for 300 ms (or after 3 s).
int SettledThreadCount() {
  int last = ThreadCount();
  absl::Time steady_since = absl::Now();
  for (const absl::Time give_up = absl::Now() + absl::Seconds(3);
       absl::Now() - steady_since < absl::Milliseconds(300) && absl::Now() < give_up;) {
    absl::SleepFor(absl::Milliseconds(20));
    const int now = ThreadCount();
    if (now != last) last = now, steady_since = absl::Now();
  }
  return last;
}

struct Rig {
  sim::SimulatorServiceImpl simulator;
  std::shared_ptr<grpc::Channel> self;
  std::unique_ptr<ControllerServiceImpl> controller;
  std::unique_ptr<GrpcServer> server;
  std::unique_ptr<v1::SimulatorService::Stub> sim;
  std::unique_ptr<v1::ControllerService::Stub> ctl;

  explicit Rig(absl::Duration arm_idle_timeout) {
    ControllerServiceOptions options;
    options.executor.pacing = ExecutorOptions::Pacing::kBackend;
    options.arm_idle_timeout = arm_idle_timeout;
    controller = std::make_unique<ControllerServiceImpl>(
        [this](const std::string& session) -> absl::StatusOr<std::unique_ptr<Arm>> {
          auto arm = std::make_unique<SimArm>(self, session);
          RETURN_IF_ERROR(arm->Connect());
          return arm;
        },
        options);
    server = std::make_unique<GrpcServer>(clasp::testing::TestServerOptions());
    server->AddService(&simulator, "clasp.v1.SimulatorService");
    server->AddService(controller.get(), "clasp.v1.ControllerService");
    EXPECT_TRUE(server->Start().ok());
    self = server->InProcessChannel();
    sim = v1::SimulatorService::NewStub(self);
    ctl = v1::ControllerService::NewStub(self);
  }
  ~Rig() { server->Shutdown(); }

  // One short session: a one-object scene, the arm sent to sleep (which opens its step
  // stream), the session closed.
  void OneSession(int seed) {
    v1::ResetRequest reset;
    reset.mutable_random()->set_seed(seed);
    reset.mutable_random()->set_num_objects(1);
    v1::ResetResponse created;
    grpc::ClientContext reset_ctx;
    ASSERT_TRUE(sim->Reset(&reset_ctx, reset, &created).ok());
    v1::SleepRequest sleep;
    sleep.set_sim_session_id(created.session_id());
    v1::SleepResponse slept;
    grpc::ClientContext sleep_ctx;
    const grpc::Status s = ctl->Sleep(&sleep_ctx, sleep, &slept);
    ASSERT_TRUE(s.ok()) << s.error_message();
    v1::CloseSessionRequest close;
    close.set_session_id(created.session_id());
    v1::CloseSessionResponse closed;
    grpc::ClientContext close_ctx;
    ASSERT_TRUE(sim->CloseSession(&close_ctx, close, &closed).ok());
  }
};

TEST(ControllerSessionLifetimeTest, FiveHundredSessionsLeaveTheThreadCountWhereItWas) {
  Rig rig(absl::Milliseconds(1));
  for (int i = 0; i < 5; ++i) rig.OneSession(i);  // warm-up: gRPC's own pools
  const int before = SettledThreadCount();
  for (int i = 0; i < 500; ++i) {
    rig.OneSession(100 + i);
    if (::testing::Test::HasFatalFailure()) return;
  }
  // gRPC's server pools grow with concurrent calls and shrink a moment later: on a loaded
  // machine give them up to 3 s to wind down before counting.
  int after = ThreadCount();
  for (const absl::Time give_up = absl::Now() + absl::Seconds(3);
       after > before + 4 && absl::Now() < give_up; after = ThreadCount()) {
    absl::SleepFor(absl::Milliseconds(50));
  }
  std::printf("threads: %d after warm-up, %d after 500 sessions\n", before, after);
  EXPECT_LE(after, before + 4);
}

TEST(ControllerSessionLifetimeTest, WithoutTheIdleReleaseEverySessionKeepsAThread) {
  // The control: arms are never released, one step stream stays open per session.
  Rig rig(absl::ZeroDuration());
  for (int i = 0; i < 5; ++i) rig.OneSession(i);
  // Counted once gRPC's pools have shrunk back: a pool thread retiring during the 20
  // sessions would otherwise hide one of the held streams (seen in CI: 36 against 37).
  const int before = SettledThreadCount();
  for (int i = 0; i < 20; ++i) rig.OneSession(100 + i);
  const int after = SettledThreadCount();
  std::printf("threads: %d after warm-up, %d after 20 sessions kept\n", before, after);
  EXPECT_GE(after, before + 20);
}

}  // namespace
}  // namespace clasp::controller
