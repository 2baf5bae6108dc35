#include "services/common/grpc/metrics_interceptor.h"

#include <string>
#include <utility>
#include <vector>

#include "absl/time/clock.h"
#include "google/protobuf/descriptor.h"
#include "services/common/metrics/metrics.h"

namespace clasp {
namespace {

using grpc::experimental::InterceptionHookPoints;

// One RPC: counted when it starts, when messages pass and when its status is sent.
class MetricsInterceptor : public grpc::experimental::Interceptor {
 public:
  explicit MetricsInterceptor(std::string method)
      : method_(std::move(method)),
        start_(absl::Now()),
        received_(metrics::GetCounter("clasp_grpc_server_msg_received_total",
                                      "Request messages received, per method (each message of "
                                      "a stream)",
                                      {{"method", method_}})),
        sent_(metrics::GetCounter("clasp_grpc_server_msg_sent_total",
                                  "Response messages sent, per method (each message of a stream)",
                                  {{"method", method_}})) {
    metrics::GetCounter("clasp_grpc_server_started_total", "RPCs started, per method",
                        {{"method", method_}})
        .Increment();
  }

  // An RPC torn down without a status (the client went away first) counts as CANCELLED.
  ~MetricsInterceptor() override {
    if (!finished_) Finish(grpc::StatusCode::CANCELLED);
  }

  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    // POST_RECV_MESSAGE with no message is the end of a client stream, not a message.
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::POST_RECV_MESSAGE) &&
        methods->GetRecvMessage() != nullptr) {
      received_.Increment();
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_MESSAGE)) {
      sent_.Increment();
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_STATUS)) {
      Finish(methods->GetSendStatus().error_code());
    }
    methods->Proceed();
  }

 private:
  void Finish(grpc::StatusCode code) {
    finished_ = true;
    // gRPC's codes are absl's, numerically.
    const metrics::Labels labels = {
        {"method", method_}, {"code", metrics::CodeLabel(static_cast<absl::StatusCode>(code))}};
    metrics::GetCounter("clasp_grpc_server_handled_total",
                        "RPCs finished, per method and gRPC status code", labels)
        .Increment();
    metrics::GetHistogram("clasp_grpc_server_handling_seconds",
                          "Time from the start of an RPC to its status, seconds",
                          metrics::LatencyBuckets_s(), labels)
        .ObserveDuration(absl::Now() - start_);
  }

  const std::string method_;
  const absl::Time start_;
  const metrics::Counter received_;
  const metrics::Counter sent_;
  bool finished_ = false;
};

class MetricsInterceptorFactory : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  grpc::experimental::Interceptor* CreateServerInterceptor(
      grpc::experimental::ServerRpcInfo* info) override {
    return new MetricsInterceptor(MethodLabel(info->method() != nullptr ? info->method() : ""));
  }
};

}  // namespace

std::string MethodLabel(const std::string& path) {
  // "/pkg.Service/Method" -> "pkg.Service.Method", the descriptor pool's full name.
  const size_t slash = path.rfind('/');
  if (path.size() < 4 || path[0] != '/' || slash == 0 || slash + 1 == path.size()) {
    return "unknown";
  }
  const std::string service = path.substr(1, slash - 1);
  const std::string method = path.substr(slash + 1);
  // gRPC's own health service is not built from protobuf's generated code.
  if (service == "grpc.health.v1.Health" && (method == "Check" || method == "Watch")) return path;
  const google::protobuf::ServiceDescriptor* descriptor =
      google::protobuf::DescriptorPool::generated_pool()->FindServiceByName(service);
  if (descriptor == nullptr || descriptor->FindMethodByName(method) == nullptr) return "unknown";
  return path;
}

std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>
MakeMetricsInterceptorFactory() {
  return std::make_unique<MetricsInterceptorFactory>();
}

void InstallMetricsInterceptor(grpc::ServerBuilder& builder) {
  std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> factories;
  factories.push_back(MakeMetricsInterceptorFactory());
  builder.experimental().SetInterceptorCreators(std::move(factories));
}

}  // namespace clasp
