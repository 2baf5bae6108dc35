#pragma once
// gRPC adapter of the coordinator: translates clasp.v1.CoordinatorService calls to the pure library.

#include "clasp/v1/coordinator.grpc.pb.h"

namespace clasp::coordinator {

// The CoordinatorService. RPCs not implemented yet answer UNIMPLEMENTED.
class CoordinatorServiceImpl final : public v1::CoordinatorService::Service {
 public:
  CoordinatorServiceImpl() = default;
};

}  // namespace clasp::coordinator
