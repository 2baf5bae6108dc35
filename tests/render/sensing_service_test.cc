// The simulator service's sensing profile (ResetRequest.sensing_profile / sensing_seed): an
// unknown profile is INVALID_ARGUMENT naming the field; under `realistic` the camera that
// Reset and Render hand out is the calibrated (erroneous) one, under `ideal` the true one.

#include <cmath>

#include "gtest/gtest.h"
#include "services/simulator/grpc/simulator_service.h"

namespace clasp::sim {
namespace {

v1::ResetRequest Request(int profile) {
  v1::ResetRequest r;
  r.mutable_random()->set_seed(4);
  r.mutable_random()->set_num_objects(3);
  r.set_sensing_profile(static_cast<v1::SensingProfile>(profile));
  return r;
}

TEST(SensingServiceTest, UnknownProfileIsRejectedByName) {
  SimulatorServiceImpl service;
  v1::ResetResponse response;
  const v1::ResetRequest request = Request(7);
  const grpc::Status s = service.Reset(nullptr, &request, &response);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(s.error_message().find("sensing_profile"), std::string::npos) << s.error_message();
}

TEST(SensingServiceTest, RealisticHandsOutTheCalibratedCamera) {
  SimulatorServiceImpl service;
  v1::ResetResponse ideal, realistic;
  const v1::ResetRequest ideal_request = Request(v1::SENSING_PROFILE_IDEAL);
  const v1::ResetRequest realistic_request = Request(v1::SENSING_PROFILE_REALISTIC);
  ASSERT_TRUE(service.Reset(nullptr, &ideal_request, &ideal).ok());
  ASSERT_TRUE(service.Reset(nullptr, &realistic_request, &realistic).ok());
  const v1::Pose& a = ideal.camera().x_base_camera();
  const v1::Pose& b = realistic.camera().x_base_camera();
  const double dx = a.position_m().x() - b.position_m().x(),
               dy = a.position_m().y() - b.position_m().y(),
               dz = a.position_m().z() - b.position_m().z();
  const double d = std::sqrt(dx * dx + dy * dy + dz * dz);
  EXPECT_GT(d, 0.0);
  EXPECT_LT(d, 0.02);
  // Render's frame carries the same calibrated camera.
  v1::RenderRequest render;
  render.set_session_id(realistic.session_id());
  v1::RenderResponse frame;
  ASSERT_TRUE(service.Render(nullptr, &render, &frame).ok());
  EXPECT_EQ(frame.frame().camera().x_base_camera().SerializeAsString(), b.SerializeAsString());
}

}  // namespace
}  // namespace clasp::sim
