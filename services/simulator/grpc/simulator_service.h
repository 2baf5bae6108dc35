#pragma once
// gRPC adapter of the simulator: translates clasp.v1.SimulatorService calls to the pure library.

#include "clasp/v1/simulator.grpc.pb.h"

namespace clasp::simulator {

// The SimulatorService. RPCs not implemented yet answer UNIMPLEMENTED.
class SimulatorServiceImpl final : public v1::SimulatorService::Service {
 public:
  SimulatorServiceImpl() = default;
};

}  // namespace clasp::simulator
