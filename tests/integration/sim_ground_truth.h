#pragma once
// Test helpers for scenes and the simulator's ground truth: an object placement for a
// SceneSpec, and ScorePlacement of one object of a session (success in the tests is this,
// never the coordinator's verdict).

#include <string>

#include "clasp/v1/simulator.grpc.pb.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "tests/integration/test_channels.h"

namespace clasp::testing {

inline v1::ObjectPlacement Place(const std::string& label, double x_m, double y_m, double yaw_rad) {
  v1::ObjectPlacement p;
  p.set_label(label);
  p.set_x_m(x_m);
  p.set_y_m(y_m);
  p.set_yaw_rad(yaw_rad);
  return p;
}

// The simulator's ScorePlacement for `object_id` of `session_id` (the coordinator's robot
// sim-0 owns the simulator's first session, "session-1").
inline v1::ScorePlacementResponse ScoreObject(int simulator_port, const std::string& session_id,
                                              int object_id) {
  auto sim = v1::SimulatorService::NewStub(TestChannel(simulator_port));
  grpc::ClientContext ctx;
  v1::ScorePlacementRequest req;
  req.set_session_id(session_id);
  req.set_object_id(object_id);
  v1::ScorePlacementResponse score;
  EXPECT_TRUE(sim->ScorePlacement(&ctx, req, &score).ok());
  return score;
}

}  // namespace clasp::testing
