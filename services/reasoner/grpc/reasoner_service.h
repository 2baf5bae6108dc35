#pragma once
// gRPC adapter of the reasoner: translates clasp.v1.ReasonerService calls to the pure library.

#include "clasp/v1/reasoner.grpc.pb.h"

namespace clasp::reasoner {

// The ReasonerService. RPCs not implemented yet answer UNIMPLEMENTED.
class ReasonerServiceImpl final : public v1::ReasonerService::Service {
 public:
  ReasonerServiceImpl() = default;
};

}  // namespace clasp::reasoner
