#pragma once
// gRPC adapter of the controller: translates clasp.v1.ControllerService calls to the pure library.

#include "clasp/v1/controller.grpc.pb.h"

namespace clasp::controller {

// The ControllerService. RPCs not implemented yet answer UNIMPLEMENTED.
class ControllerServiceImpl final : public v1::ControllerService::Service {
 public:
  ControllerServiceImpl() = default;
};

}  // namespace clasp::controller
