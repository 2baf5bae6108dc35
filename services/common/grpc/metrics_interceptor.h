#pragma once
// Per-RPC Prometheus metrics for every CLASP server, as one gRPC server interceptor:
//   clasp_grpc_server_started_total{method}             RPCs begun
//   clasp_grpc_server_handled_total{method, code}       RPCs finished, by gRPC status code
//   clasp_grpc_server_handling_seconds{method, code}    their latency (histogram)
//   clasp_grpc_server_msg_received_total{method}        request messages (streams: each)
//   clasp_grpc_server_msg_sent_total{method}            response messages (streams: each)
// `method` is the full method path ("/clasp.v1.JudgerService/Judge") when this binary knows
// the method, else "unknown": a client can send any path, labels stay a fixed set.

#include <memory>

#include "grpcpp/server_builder.h"
#include "grpcpp/support/server_interceptor.h"

namespace clasp {

// A factory of the interceptor above; the series go to clasp::metrics' process registry.
std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>
MakeMetricsInterceptorFactory();

// Installs MakeMetricsInterceptorFactory() as the builder's interceptor list (gRPC 1.51 has
// only SetInterceptorCreators, which replaces the list: call it where the list is made).
void InstallMetricsInterceptor(grpc::ServerBuilder& builder);

// The `method` label for a full method path: the path itself when it names a method of this
// binary's generated protos or grpc.health.v1.Health, else "unknown".
std::string MethodLabel(const std::string& path);

}  // namespace clasp
