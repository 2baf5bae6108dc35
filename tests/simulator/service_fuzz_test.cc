// SimulatorService under random and hostile input over gRPC: 2,000 random Reset specs (valid,
// overlapping, inside the robot, off the table, non-finite, unknown labels) each followed by
// ground truth and scoring of every object, and 200 random joint-command streams (NaN,
// extremes, limits, fast reversals, unknown gripper modes). No call may answer UNKNOWN or
// INTERNAL, the server must not crash, and its memory stays bounded (RSS printed).
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <random>
#include <string>

#include "absl/strings/match.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "gtest/gtest.h"
#include "services/common/grpc/server.h"
#include "services/common/robot/wx250s.h"
#include "services/simulator/grpc/simulator_service.h"
#include "services/simulator/object_catalog.h"
#include "tests/test_server_options.h"

namespace clasp::sim {
namespace {

long RssKiB() {
  std::ifstream status("/proc/self/status");
  std::string key;
  long value = 0;
  while (status >> key) {
    if (key == "VmRSS:") {
      status >> value;
      return value;
    }
    status.ignore(std::numeric_limits<std::streamsize>::max(), '\n');
  }
  return 0;
}

class SimulatorFuzzTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = std::make_unique<GrpcServer>(clasp::testing::TestServerOptions());
    server_->AddService(&service_, "clasp.v1.SimulatorService");
    ASSERT_TRUE(server_->Start().ok());
    stub_ = v1::SimulatorService::NewStub(MakeChannel(server_->address()));
  }

  // Counts a status; anything but the codes a client can act on fails the test.
  void Count(const grpc::Status& s, const char* rpc) {
    ++codes_[s.error_code()];
    EXPECT_NE(s.error_code(), grpc::StatusCode::UNKNOWN) << rpc << ": " << s.error_message();
    EXPECT_NE(s.error_code(), grpc::StatusCode::INTERNAL) << rpc << ": " << s.error_message();
    EXPECT_NE(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED)
        << rpc << ": " << s.error_message();
  }

  void PrintCodes() {
    for (const auto& [code, n] : codes_) std::printf("  status %d: %d calls\n", code, n);
  }

  SimulatorServiceImpl service_;
  std::unique_ptr<GrpcServer> server_;
  std::unique_ptr<v1::SimulatorService::Stub> stub_;
  std::map<int, int> codes_;
};

double Hostile(std::mt19937_64& rng, double lo, double hi) {
  const int k = std::uniform_int_distribution<int>(0, 39)(rng);
  if (k == 0) return std::numeric_limits<double>::quiet_NaN();
  if (k == 1) return std::numeric_limits<double>::infinity();
  if (k == 2) return -1e12;
  return std::uniform_real_distribution<double>(lo, hi)(rng);
}

TEST_F(SimulatorFuzzTest, RandomResetSpecsNeverAnswerUnknown) {
  std::mt19937_64 rng(12);
  std::string session;
  {
    grpc::ClientContext ctx;
    v1::ResetRequest req;
    req.mutable_random()->set_seed(1);
    v1::ResetResponse resp;
    ASSERT_TRUE(stub_->Reset(&ctx, req, &resp).ok());
    session = resp.session_id();
  }
  const long rss0 = RssKiB();
  int built = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    v1::ResetRequest req;
    req.set_session_id(session);
    req.set_episode_type(v1::EPISODE_TYPE_TASK);
    const int n = std::uniform_int_distribution<int>(1, 11)(rng);
    for (int i = 0; i < n; ++i) {
      v1::ObjectPlacement* p = req.mutable_spec()->add_objects();
      const int c = std::uniform_int_distribution<int>(0, kNumObjectClasses + 1)(rng);
      p->set_label(c >= 1 && c <= kNumObjectClasses
                       ? std::string(ObjectClassName(static_cast<ObjectClass>(c)))
                       : (c == 0 ? "" : "unicorn"));
      // Mostly in front of the robot, often near or inside it, sometimes off the table.
      p->set_x_m(Hostile(rng, -0.35, 0.95));
      p->set_y_m(Hostile(rng, -0.65, 0.65));
      p->set_yaw_rad(Hostile(rng, -4.0, 4.0));
    }
    grpc::ClientContext ctx;
    v1::ResetResponse resp;
    const grpc::Status s = stub_->Reset(&ctx, req, &resp);
    Count(s, "Reset");
    if (!s.ok()) continue;
    ++built;
    grpc::ClientContext gt_ctx;
    v1::GetGroundTruthRequest gt_req;
    gt_req.set_session_id(session);
    v1::GetGroundTruthResponse gt;
    const grpc::Status gs = stub_->GetGroundTruth(&gt_ctx, gt_req, &gt);
    Count(gs, "GetGroundTruth");
    for (const v1::ObjectState& o : gt.objects()) {
      // Every object of an accepted scene stays where it was put (nothing is flung).
      EXPECT_FALSE(o.off_table()) << o.label() << " trial " << trial;
      grpc::ClientContext sc_ctx;
      v1::ScorePlacementRequest sc;
      sc.set_session_id(session);
      sc.set_object_id(o.id());
      v1::ScorePlacementResponse sr;
      Count(stub_->ScorePlacement(&sc_ctx, sc, &sr), "ScorePlacement");
    }
  }
  const long rss1 = RssKiB();
  std::printf("2000 random Reset specs: %d built; RSS %ld -> %ld KiB\n", built, rss0, rss1);
  PrintCodes();
  EXPECT_GT(built, 100);
  EXPECT_LT(rss1 - rss0, 200 * 1024);
}

TEST_F(SimulatorFuzzTest, RandomJointCommandStreamsNeverAnswerUnknown) {
  std::mt19937_64 rng(34);
  const robot::ArmDescription& arm = robot::Wx250s();
  const long rss0 = RssKiB();
  int steps_ok = 0, diverged = 0;
  std::string session;
  for (int stream_index = 0; stream_index < 200; ++stream_index) {
    {
      grpc::ClientContext ctx;
      v1::ResetRequest req;
      req.set_session_id(session);
      req.mutable_random()->set_seed(stream_index);
      req.mutable_random()->set_num_objects(1 + stream_index % 10);
      req.set_episode_type(v1::EPISODE_TYPE_TASK);
      v1::ResetResponse resp;
      const grpc::Status s = stub_->Reset(&ctx, req, &resp);
      Count(s, "Reset");
      ASSERT_TRUE(s.ok()) << s.error_message();
      session = resp.session_id();
    }
    grpc::ClientContext ctx;
    auto stream = stub_->StreamSteps(&ctx);
    robot::JointVector q = arm.sleep_pose_rad;
    for (int k = 0; k < 25; ++k) {
      v1::StepRequest req;
      req.set_session_id(session);
      const int kind = std::uniform_int_distribution<int>(0, 19)(rng);
      for (int i = 0; i < robot::kNumArmJoints; ++i) {
        const auto& j = arm.joints[i];
        double goal = std::uniform_real_distribution<double>(j.lower_rad, j.upper_rad)(rng);
        if (kind == 0) goal = (k % 2 == 0) ? j.lower_rad : j.upper_rad;  // fast reversals
        if (kind == 1 && i == k % 6) goal = Hostile(rng, j.lower_rad - 0.5, j.upper_rad + 0.5);
        q[i] = goal;
        req.mutable_command()->add_position_rad(q[i]);
      }
      // A bad gripper mode or effort now and then (each ends the stream with its error).
      const int g = std::uniform_int_distribution<int>(0, 59)(rng);
      req.mutable_command()->set_gripper(static_cast<v1::GripperMode>(g == 0 ? 99 : g % 3));
      const bool bad_effort = std::uniform_int_distribution<int>(0, 59)(rng) == 0;
      req.mutable_command()->set_gripper_effort_fraction(
          bad_effort ? Hostile(rng, -2.0, 2.0) : std::uniform_real_distribution<double>(0, 1)(rng));
      req.mutable_command()->set_stop_on_contact(k % 3 == 0);
      v1::StepResponse resp;
      if (!stream->Write(req) || !stream->Read(&resp)) break;
      ++steps_ok;
    }
    stream->WritesDone();
    const grpc::Status s = stream->Finish();
    Count(s, "StreamSteps");
    if (absl::StrContains(s.error_message(), "diverged")) ++diverged;
  }
  const long rss1 = RssKiB();
  std::printf("200 random command streams: %d steps taken, %d diverged; RSS %ld -> %ld KiB\n",
              steps_ok, diverged, rss0, rss1);
  PrintCodes();
  EXPECT_GT(steps_ok, 1000);
  EXPECT_LT(rss1 - rss0, 200 * 1024);
}

}  // namespace
}  // namespace clasp::sim
