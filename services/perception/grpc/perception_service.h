#pragma once
// gRPC adapter of perception: clasp.v1.PerceptionService over clasp::perception::Perceiver.

#include "clasp/v1/perception.grpc.pb.h"
#include "services/perception/perceiver.h"

namespace clasp::perception {

class PerceptionServiceImpl final : public v1::PerceptionService::Service {
 public:
  // `default_backend` serves requests that leave the backend unspecified.
  PerceptionServiceImpl(Perceiver perceiver, PerceptionBackend default_backend,
                        PerceiveOptions base_options = {});

  grpc::Status Perceive(grpc::ServerContext* context, const v1::PerceiveRequest* request,
                        v1::PerceiveResponse* response) override;
  grpc::Status StreamPerceive(
      grpc::ServerContext* context,
      grpc::ServerReaderWriter<v1::PerceiveResponse, v1::PerceiveRequest>* stream) override;

 private:
  // Runs one request, updating `state` when given (streams keep their table model).
  absl::Status PerceiveOne(const v1::PerceiveRequest& request, StreamState* state,
                           v1::PerceiveResponse* response) const;

  Perceiver perceiver_;
  PerceptionBackend default_backend_;
  PerceiveOptions base_options_;
};

}  // namespace clasp::perception
