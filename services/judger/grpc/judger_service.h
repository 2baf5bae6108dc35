#pragma once
// gRPC adapter of the judger: translates clasp.v1.JudgerService calls to the pure library.

#include "clasp/v1/judger.grpc.pb.h"

namespace clasp::judger {

// The JudgerService. RPCs not implemented yet answer UNIMPLEMENTED.
class JudgerServiceImpl final : public v1::JudgerService::Service {
 public:
  JudgerServiceImpl() = default;
};

}  // namespace clasp::judger
