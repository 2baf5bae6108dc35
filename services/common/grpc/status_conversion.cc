#include "services/common/grpc/status_conversion.h"

#include <exception>
#include <new>
#include <string>

#include "absl/strings/str_cat.h"
#include "spdlog/spdlog.h"

namespace clasp {

grpc::Status ToGrpcStatus(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()), std::string(status.message()));
}

absl::Status FromGrpcStatus(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

grpc::Status GuardedStatus(std::string_view rpc, const std::function<absl::Status()>& body) {
  try {
    const absl::Status s = body();
    if (s.code() == absl::StatusCode::kUnknown) {
      // UNKNOWN says nothing (a peer's unexplained failure passed on): the handler failed
      // for a reason of its own, named by the message.
      return grpc::Status(grpc::StatusCode::INTERNAL, std::string(s.message()));
    }
    return ToGrpcStatus(s);
  } catch (const std::bad_alloc&) {
    spdlog::error("{}: out of memory", rpc);
    return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                        absl::StrCat(std::string(rpc), ": out of memory"));
  } catch (const std::exception& e) {
    spdlog::error("{}: internal error: {}", rpc, e.what());
    return grpc::Status(grpc::StatusCode::INTERNAL,
                        absl::StrCat(std::string(rpc), ": internal error: ", e.what()));
  } catch (...) {
    spdlog::error("{}: internal error: a non-standard exception", rpc);
    return grpc::Status(
        grpc::StatusCode::INTERNAL,
        absl::StrCat(std::string(rpc), ": internal error: a non-standard exception"));
  }
}

}  // namespace clasp
