#pragma once
// absl::Status <-> grpc::Status. The canonical codes match numerically, so one cast does it.

#include "absl/status/status.h"
#include "grpcpp/support/status.h"

namespace clasp {

grpc::Status ToGrpcStatus(const absl::Status& status);
absl::Status FromGrpcStatus(const grpc::Status& status);

}  // namespace clasp
