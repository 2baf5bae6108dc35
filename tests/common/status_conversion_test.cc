#include "services/common/grpc/status_conversion.h"

#include <new>
#include <stdexcept>

#include "gtest/gtest.h"

namespace clasp {
namespace {

TEST(StatusConversionTest, EveryCanonicalCodeRoundTrips) {
  for (int code = 0; code <= 16; ++code) {
    const absl::Status in(static_cast<absl::StatusCode>(code), code == 0 ? "" : "why");
    const grpc::Status g = ToGrpcStatus(in);
    EXPECT_EQ(static_cast<int>(g.error_code()), code);
    const absl::Status back = FromGrpcStatus(g);
    EXPECT_EQ(back, in) << "code " << code;
  }
}

TEST(StatusConversionTest, MessageIsKept) {
  const grpc::Status g = ToGrpcStatus(absl::InvalidArgumentError("frame.depth: empty"));
  EXPECT_EQ(g.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(g.error_message(), "frame.depth: empty");
}

TEST(GuardedStatusTest, NoHandlerAnswersUnknown) {
  EXPECT_TRUE(GuardedStatus("Rpc", [] { return absl::OkStatus(); }).ok());
  const grpc::Status invalid =
      GuardedStatus("Rpc", [] { return absl::InvalidArgumentError("objects[2]: overlaps"); });
  EXPECT_EQ(invalid.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(invalid.error_message(), "objects[2]: overlaps");
  const grpc::Status unknown =
      GuardedStatus("Rpc", [] { return absl::UnknownError("peer: Socket closed"); });
  EXPECT_EQ(unknown.error_code(), grpc::StatusCode::INTERNAL);
  EXPECT_EQ(unknown.error_message(), "peer: Socket closed");
  const grpc::Status oom =
      GuardedStatus("Render", []() -> absl::Status { throw std::bad_alloc(); });
  EXPECT_EQ(oom.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_EQ(oom.error_message(), "Render: out of memory");
  const grpc::Status thrown = GuardedStatus(
      "Step", []() -> absl::Status { throw std::out_of_range("vector::_M_range_check"); });
  EXPECT_EQ(thrown.error_code(), grpc::StatusCode::INTERNAL);
  EXPECT_EQ(thrown.error_message(), "Step: internal error: vector::_M_range_check");
  const grpc::Status odd = GuardedStatus("Step", []() -> absl::Status { throw 42; });
  EXPECT_EQ(odd.error_code(), grpc::StatusCode::INTERNAL);
}

}  // namespace
}  // namespace clasp
