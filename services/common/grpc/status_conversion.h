#pragma once
// absl::Status <-> grpc::Status. The canonical codes match numerically, so one cast does it.

#include <functional>
#include <string_view>

#include "absl/status/status.h"
#include "grpcpp/support/status.h"

namespace clasp {

grpc::Status ToGrpcStatus(const absl::Status& status);
absl::Status FromGrpcStatus(const grpc::Status& status);

// Runs a handler's body and returns its status; an exception escaping it becomes a status
// that says what happened (gRPC would answer UNKNOWN "Unexpected error in RPC handling"):
// std::bad_alloc -> RESOURCE_EXHAUSTED, anything else -> INTERNAL, naming `rpc`. A body that
// returns UNKNOWN answers INTERNAL with its message: no handler answers UNKNOWN. Every
// service's handlers run in it.
grpc::Status GuardedStatus(std::string_view rpc, const std::function<absl::Status()>& body);

}  // namespace clasp
