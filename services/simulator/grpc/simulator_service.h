#pragma once
// gRPC adapter of the simulator: clasp.v1.SimulatorService over clasp::sim::SessionManager.
// Each session is one ODE world with its own camera; a session is leased for the length of
// one call (or one step of a stream), so sessions run in parallel and never interleave.

#include <map>
#include <mutex>
#include <string>

#include "clasp/v1/simulator.grpc.pb.h"
#include "services/common/camera.h"
#include "services/common/grpc/proto_conversions.h"
#include "services/simulator/render/renderer.h"
#include "services/simulator/session_manager.h"

namespace clasp::sim {

class SimulatorServiceImpl final : public v1::SimulatorService::Service {
 public:
  explicit SimulatorServiceImpl(SessionOptions options = {});

  grpc::Status Reset(grpc::ServerContext* context, const v1::ResetRequest* request,
                     v1::ResetResponse* response) override;
  grpc::Status Step(grpc::ServerContext* context, const v1::StepRequest* request,
                    v1::StepResponse* response) override;
  grpc::Status StreamSteps(
      grpc::ServerContext* context,
      grpc::ServerReaderWriter<v1::StepResponse, v1::StepRequest>* stream) override;
  grpc::Status Render(grpc::ServerContext* context, const v1::RenderRequest* request,
                      v1::RenderResponse* response) override;
  grpc::Status StreamFrames(grpc::ServerContext* context, const v1::StreamFramesRequest* request,
                            grpc::ServerWriter<v1::RenderResponse>* writer) override;
  grpc::Status GetGroundTruth(grpc::ServerContext* context,
                              const v1::GetGroundTruthRequest* request,
                              v1::GetGroundTruthResponse* response) override;
  grpc::Status ScorePlacement(grpc::ServerContext* context,
                              const v1::ScorePlacementRequest* request,
                              v1::ScorePlacementResponse* response) override;
  grpc::Status CloseSession(grpc::ServerContext* context, const v1::CloseSessionRequest* request,
                            v1::CloseSessionResponse* response) override;
  grpc::Status KeepAlive(grpc::ServerContext* context, const v1::KeepAliveRequest* request,
                         v1::KeepAliveResponse* response) override;

 private:
  struct CameraConfig {
    int width_px = 128;
    int height_px = 128;
    double tilt_rad = 0.0;
  };

  absl::Status StepOne(const v1::StepRequest& request, v1::StepResponse* response);
  // Renders the session's world into `out` (its buffers reused); width/height 0 = the
  // session's camera size.
  absl::Status RenderFrame(SessionManager::Lease& lease, int width_px, int height_px,
                           bool instance_ids, const FrameEncoding& encoding, v1::Frame* out);
  absl::StatusOr<CameraConfig> CameraOf(const std::string& session_id) const;

  SessionManager sessions_;
  // Random hex chosen at construction (ResetResponse/KeepAliveResponse.simulator_instance).
  const std::string instance_;
  render::Renderer renderer_;
  mutable std::mutex cameras_mu_;
  std::map<std::string, CameraConfig> cameras_;
};

}  // namespace clasp::sim
