#pragma once
// gRPC adapter of the perception: translates clasp.v1.PerceptionService calls to the pure library.

#include "clasp/v1/perception.grpc.pb.h"

namespace clasp::perception {

// The PerceptionService. RPCs not implemented yet answer UNIMPLEMENTED.
class PerceptionServiceImpl final : public v1::PerceptionService::Service {
 public:
  PerceptionServiceImpl() = default;
};

}  // namespace clasp::perception
