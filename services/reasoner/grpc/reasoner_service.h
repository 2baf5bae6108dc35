#pragma once
// gRPC adapter of the reasoner: clasp.v1.ReasonerService over clasp::reasoner::Reasoner.

#include <memory>

#include "clasp/v1/reasoner.grpc.pb.h"
#include "services/reasoner/reasoner.h"

namespace clasp::reasoner {

class ReasonerServiceImpl final : public v1::ReasonerService::Service {
 public:
  // `analytic` is required; `vlm` may be null (then VLM requests get FAILED_PRECONDITION).
  // `default_backend` serves requests that leave the backend unspecified.
  ReasonerServiceImpl(std::unique_ptr<Reasoner> analytic, std::unique_ptr<Reasoner> vlm,
                      Backend default_backend);

  // A server with the analytic backend only (used by clasp-stack and tests).
  static std::unique_ptr<ReasonerServiceImpl> AnalyticOnly();

  grpc::Status Reason(grpc::ServerContext* context, const v1::ReasonRequest* request,
                      v1::ReasonResponse* response) override;
  grpc::Status ReasonStream(grpc::ServerContext* context, const v1::ReasonRequest* request,
                            grpc::ServerWriter<v1::ReasonStreamEvent>* writer) override;

 private:
  std::unique_ptr<Reasoner> analytic_;
  std::unique_ptr<Reasoner> vlm_;
  Backend default_backend_;
};

}  // namespace clasp::reasoner
