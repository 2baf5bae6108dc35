#pragma once
// gRPC adapter of the judger: clasp.v1.JudgerService over clasp::judger::Judge.

#include "clasp/v1/judger.grpc.pb.h"
#include "services/judger/judger.h"

namespace clasp::judger {

class JudgerServiceImpl final : public v1::JudgerService::Service {
 public:
  explicit JudgerServiceImpl(JudgerConfig config = {}) : config_(config) {}

  grpc::Status Judge(grpc::ServerContext* context, const v1::JudgeRequest* request,
                     v1::JudgeResponse* response) override;

 private:
  JudgerConfig config_;
};

}  // namespace clasp::judger
